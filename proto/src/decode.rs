//! Decoding a payload and checking it in one step: what every receiver of a message does.

use crate::descriptor::Named;
use crate::validate::{Validate, ValidationError};
use thiserror::Error;

/// A payload that could not be used.
#[derive(Debug, Error)]
pub enum WireError {
    /// Not a valid protobuf encoding of the expected type.
    #[error("payload does not decode as {type_name}: {source}")]
    Decode {
        /// Expected type.
        type_name: &'static str,
        /// prost's error.
        source: prost::DecodeError,
    },
    /// Decodes, but the content is not usable.
    #[error("invalid {type_name}: {source}")]
    Invalid {
        /// Type name.
        type_name: &'static str,
        /// What is wrong.
        source: ValidationError,
    },
}

/// Decodes a payload and validates it. Pure: the typed subscriber and queryable call it, tests too.
pub fn decode_checked<M>(bytes: &[u8]) -> Result<M, WireError>
where
    M: prost::Message + Default + Validate + Named,
{
    let msg = M::decode(bytes).map_err(|source| WireError::Decode {
        type_name: M::FULL_NAME,
        source,
    })?;
    msg.validate().map_err(|source| WireError::Invalid {
        type_name: M::FULL_NAME,
        source,
    })?;
    Ok(msg)
}
