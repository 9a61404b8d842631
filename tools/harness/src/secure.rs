//! `pushctl mesh certs` and `pushctl mesh policy`: the files of the secure mesh
//! (`push_node::secure`). A lab CA, one certificate and key per identity (its common name is
//! the identity the router's policy knows), one random password per identity and the router's
//! dictionary for the password mode, and the policy itself. Pure Rust (rcgen), no openssl.

use anyhow::{bail, Context, Result};
use push_node::secure::{files, policy_file_text, IDENTITIES};
use rand::Rng;
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use std::path::{Path, PathBuf};

/// `pushctl mesh ...`
#[derive(Debug, clap::Subcommand)]
pub enum MeshCommand {
    /// Make a lab CA and a certificate, key and password for every identity (and the router's
    /// policy and password dictionary) in a new directory: what `--secure DIR` reads.
    Certs(CertsArgs),
    /// Print the router's access-control policy (generated from the stack's key expressions).
    Policy,
}

/// Arguments of `pushctl mesh certs`.
#[derive(Debug, clap::Args)]
pub struct CertsArgs {
    /// The directory to create (it must not exist, or be empty).
    #[arg(long)]
    pub out: PathBuf,
    /// Host names or addresses the nodes are reached at (the router's, at least), besides
    /// localhost and 127.0.0.1 (repeatable): a TLS client checks the name it connects to against
    /// the certificate.
    #[arg(long = "host", value_delimiter = ',')]
    pub hosts: Vec<String>,
    /// Days the certificates are valid.
    #[arg(long, default_value_t = 365)]
    pub days: u32,
    /// Only these identities (default: all of them).
    #[arg(long = "identity", value_delimiter = ',')]
    pub identities: Vec<String>,
    /// Name of the CA (its common name): a lab's own.
    #[arg(long, default_value = "push lab CA")]
    pub ca_name: String,
}

fn write_private(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600))
            .with_context(|| format!("restricting {}", path.display()))?;
    }
    Ok(())
}

fn validity(params: &mut CertificateParams, days: u32) {
    let now = rcgen::date_time_ymd(2000, 1, 1);
    let today = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let start = now + std::time::Duration::from_secs(today.saturating_sub(946_684_800))
        - std::time::Duration::from_secs(3600);
    params.not_before = start;
    params.not_after = start + std::time::Duration::from_secs(u64::from(days) * 86_400);
}

/// Writes the secure directory; returns the files written.
pub fn make_certs(args: &CertsArgs) -> Result<Vec<PathBuf>> {
    if args.days == 0 {
        bail!("--days must be at least 1");
    }
    let identities: Vec<String> = if args.identities.is_empty() {
        IDENTITIES.iter().map(|s| s.to_string()).collect()
    } else {
        for id in &args.identities {
            if !IDENTITIES.contains(&id.as_str()) {
                bail!(
                    "unknown identity {id}: the policy knows {}",
                    IDENTITIES.join(", ")
                );
            }
        }
        args.identities.clone()
    };
    if args.out.exists()
        && std::fs::read_dir(&args.out)
            .map(|mut d| d.next().is_some())
            .unwrap_or(true)
    {
        bail!(
            "{} exists and is not empty: certificates are made into a new directory",
            args.out.display()
        );
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut written = Vec::new();
    let ca_key = KeyPair::generate().context("generating the CA key")?;
    let mut ca = CertificateParams::new(Vec::<String>::new())?;
    ca.distinguished_name
        .push(DnType::CommonName, args.ca_name.as_str());
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca.key_usages = vec![
        KeyUsagePurpose::KeyCertSign,
        KeyUsagePurpose::CrlSign,
        KeyUsagePurpose::DigitalSignature,
    ];
    validity(&mut ca, args.days);
    let ca_cert = ca.self_signed(&ca_key).context("signing the CA")?;
    let ca_path = args.out.join(files::CA);
    std::fs::write(&ca_path, ca_cert.pem())
        .with_context(|| format!("writing {}", ca_path.display()))?;
    write_private(&args.out.join("ca.key"), &ca_key.serialize_pem())?;
    written.push(ca_path);
    let issuer = Issuer::new(ca, ca_key);
    let mut names = vec!["localhost".to_string(), "127.0.0.1".to_string()];
    names.extend(args.hosts.iter().cloned());
    let mut users = String::new();
    let mut rng = rand::rng();
    for id in &identities {
        let key = KeyPair::generate().with_context(|| format!("generating the key of {id}"))?;
        let mut p = CertificateParams::new(names.clone())
            .with_context(|| format!("the names {names:?}"))?;
        p.distinguished_name.push(DnType::CommonName, id.as_str());
        p.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        p.key_usages = vec![
            KeyUsagePurpose::DigitalSignature,
            KeyUsagePurpose::KeyEncipherment,
        ];
        validity(&mut p, args.days);
        let cert = p
            .signed_by(&key, &issuer)
            .with_context(|| format!("signing the certificate of {id}"))?;
        let cert_path = args.out.join(files::cert(id));
        std::fs::write(&cert_path, cert.pem())
            .with_context(|| format!("writing {}", cert_path.display()))?;
        write_private(&args.out.join(files::key(id)), &key.serialize_pem())?;
        let password: String = (0..24)
            .map(|_| {
                const ALPHABET: &[u8] = b"abcdefghijkmnpqrstuvwxyzABCDEFGHJKLMNPQRSTUVWXYZ23456789";
                ALPHABET[rng.random_range(0..ALPHABET.len())] as char
            })
            .collect();
        write_private(&args.out.join(files::password(id)), &password)?;
        users.push_str(&format!("{id}:{password}\n"));
        written.push(cert_path);
    }
    write_private(&args.out.join(files::USERS), &users)?;
    let policy = args.out.join(files::POLICY);
    std::fs::write(&policy, policy_file_text())
        .with_context(|| format!("writing {}", policy.display()))?;
    written.push(policy);
    Ok(written)
}

/// `pushctl mesh ...`
pub fn run(cmd: &MeshCommand) -> Result<()> {
    match cmd {
        MeshCommand::Policy => {
            print!("{}", policy_file_text());
            Ok(())
        }
        MeshCommand::Certs(args) => {
            let files = make_certs(args)?;
            println!(
                "{}: the lab CA, {} identities (certificate, key, password), the router's policy and password dictionary. Keep the .key and .password files private; give each machine the CA and its own identities' files.",
                args.out.display(),
                files.len().saturating_sub(2)
            );
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_policy_file_is_the_generated_one() {
        let shipped = include_str!("../../pushctl/secure/acl.json5");
        assert_eq!(
            shipped,
            policy_file_text(),
            "regenerate it: pushctl mesh policy > tools/pushctl/secure/acl.json5"
        );
    }

    #[test]
    fn certs_are_made_into_a_new_directory_for_every_identity() {
        let dir = std::env::temp_dir().join(format!("push-certs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let args = CertsArgs {
            out: dir.clone(),
            hosts: vec!["lab-pc".into()],
            days: 30,
            identities: vec![],
            ca_name: "test CA".into(),
        };
        make_certs(&args).unwrap();
        for id in IDENTITIES {
            for f in [files::cert(id), files::key(id), files::password(id)] {
                assert!(dir.join(&f).is_file(), "{f}");
            }
            push_node::secure::check_dir(&dir, id, push_node::secure::SecureMode::Tls).unwrap();
        }
        let users = std::fs::read_to_string(dir.join(files::USERS)).unwrap();
        assert_eq!(users.lines().count(), IDENTITIES.len());
        assert!(
            make_certs(&args).is_err(),
            "never over an existing directory"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
