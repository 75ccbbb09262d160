//! The Zenoh link flags shared by every command that talks to a robot: TLS (one CA, this side's
//! certificate and key, all three or none) and the robot's access-control file.

use std::io::Read;
use std::path::{Path, PathBuf};

use anyhow::Context;
use ropeline_schemas::link::{AccessControl, MAX_ACL_BYTES, TlsFiles};

#[derive(Debug, Clone, Default, clap::Args)]
pub struct TlsArgs {
    /// CA certificate (PEM) that signs every peer's certificate. With --tls-cert and --tls-key,
    /// every link is TLS with client certificates: endpoints are written tls/HOST:PORT.
    #[arg(long, requires_all = ["tls_cert", "tls_key"])]
    pub tls_ca: Option<PathBuf>,
    /// This side's certificate (PEM), signed by --tls-ca; a robot's must name its address.
    #[arg(long, requires_all = ["tls_ca", "tls_key"])]
    pub tls_cert: Option<PathBuf>,
    /// This side's private key (PEM).
    #[arg(long, requires_all = ["tls_ca", "tls_cert"])]
    pub tls_key: Option<PathBuf>,
}

impl TlsArgs {
    /// The certificate files, if TLS is configured (clap has checked that all three are given),
    /// each checked to be a readable file so that a wrong path is named before Zenoh starts.
    pub fn files(&self) -> anyhow::Result<Option<TlsFiles>> {
        let (Some(ca), Some(certificate), Some(private_key)) = (&self.tls_ca, &self.tls_cert, &self.tls_key) else {
            return Ok(None);
        };
        for (flag, path) in [
            ("--tls-ca", ca),
            ("--tls-cert", certificate),
            ("--tls-key", private_key),
        ] {
            std::fs::File::open(path).with_context(|| format!("{flag} {}: cannot read it", path.display()))?;
        }
        Ok(Some(TlsFiles {
            ca: ca.clone(),
            certificate: certificate.clone(),
            private_key: private_key.clone(),
        }))
    }
}

/// Zenoh's `access_control` section from a JSON5 file (`--acl`), read up to its size limit.
pub fn read_acl_file(path: &Path) -> anyhow::Result<AccessControl> {
    let file = std::fs::File::open(path).with_context(|| format!("--acl {}: cannot read it", path.display()))?;
    let mut text = String::new();
    file.take(MAX_ACL_BYTES as u64 + 1)
        .read_to_string(&mut text)
        .with_context(|| format!("--acl {}: not UTF-8 text", path.display()))?;
    AccessControl::zenoh_rules(text).with_context(|| format!("--acl {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn acl_files_are_read_within_their_bound_and_named_in_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("acl.json5");
        std::fs::write(&path, vec![b' '; MAX_ACL_BYTES + 10]).unwrap();
        let err = format!("{:#}", read_acl_file(&path).unwrap_err());
        assert!(err.contains("acl.json5") && err.contains("more than"), "{err}");
        std::fs::write(&path, "{ enabled: true }").unwrap();
        assert_eq!(
            read_acl_file(&path).unwrap(),
            AccessControl::ZenohRules("{ enabled: true }".into())
        );
        let missing = format!("{:#}", read_acl_file(&dir.path().join("nope.json5")).unwrap_err());
        assert!(missing.contains("nope.json5"), "{missing}");
    }

    #[test]
    fn a_missing_certificate_is_named_with_its_flag() {
        let dir = tempfile::tempdir().unwrap();
        let ca = dir.path().join("ca.pem");
        std::fs::write(&ca, "x").unwrap();
        let args = TlsArgs {
            tls_ca: Some(ca.clone()),
            tls_cert: Some(dir.path().join("missing.pem")),
            tls_key: Some(ca),
        };
        let err = format!("{:#}", args.files().unwrap_err());
        assert!(err.contains("--tls-cert") && err.contains("missing.pem"), "{err}");
        assert!(TlsArgs::default().files().unwrap().is_none());
    }
}
