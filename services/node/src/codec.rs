//! The Zenoh encoding that names a message type (decoding with validation is
//! [`push_proto::decode_checked`]).

use push_proto::descriptor::Named;
use zenoh::bytes::Encoding;

/// The Zenoh encoding our messages carry: `application/protobuf` with the message name as schema,
/// so a logger can name the type of what it records.
pub fn encoding_of<M: Named>() -> Encoding {
    Encoding::APPLICATION_PROTOBUF.with_schema(M::FULL_NAME)
}

/// The message type named by an encoding made with [`encoding_of`] (`None` for other encodings).
pub fn message_type_of(encoding: &Encoding) -> Option<String> {
    let text = encoding.to_string();
    let (mime, schema) = text.split_once(';')?;
    (mime == "application/protobuf" && !schema.is_empty()).then(|| schema.to_string())
}
