//! A certificate authority for tests (feature `test-ca`): makes a CA and certificates signed by
//! it at run time, as PEM files in one folder, for TLS links on 127.0.0.1. Never for deployment:
//! keys are written unprotected and certificates never expire in a test's lifetime.

use std::path::{Path, PathBuf};

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair, KeyUsagePurpose,
};
use ropeline_schemas::link::TlsFiles;

#[derive(Debug, thiserror::Error)]
pub enum TestCaError {
    #[error("making a test certificate: {0}")]
    Certificate(#[from] rcgen::Error),
    #[error("writing {path}: {source}")]
    Write { path: PathBuf, source: std::io::Error },
}

fn write(path: &Path, text: String) -> Result<(), TestCaError> {
    std::fs::write(path, text).map_err(|source| TestCaError::Write {
        path: path.to_owned(),
        source,
    })
}

/// A CA whose certificates are written into `dir`.
pub struct TestCa {
    dir: PathBuf,
    name: String,
    issuer: Issuer<'static, KeyPair>,
}

impl TestCa {
    /// A new CA named `name`, its certificate written to `dir/<name>-ca.pem`.
    pub fn new(dir: &Path, name: &str) -> Result<Self, TestCaError> {
        let key = KeyPair::generate()?;
        let mut params = CertificateParams::new(Vec::<String>::new())?;
        params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        params
            .distinguished_name
            .push(DnType::CommonName, format!("ropeline test CA {name}"));
        params.key_usages = vec![
            KeyUsagePurpose::KeyCertSign,
            KeyUsagePurpose::CrlSign,
            KeyUsagePurpose::DigitalSignature,
        ];
        let cert = params.self_signed(&key)?;
        let ca = Self {
            dir: dir.to_owned(),
            name: name.to_owned(),
            issuer: Issuer::new(params, key),
        };
        write(&ca.ca_file(), cert.pem())?;
        Ok(ca)
    }

    /// This CA's certificate file.
    pub fn ca_file(&self) -> PathBuf {
        self.dir.join(format!("{}-ca.pem", self.name))
    }

    /// A certificate and key for `common_name`, valid as a server at 127.0.0.1 or localhost and as
    /// a client, trusting `trust`'s CA (`None`: this one).
    pub fn issue(&self, common_name: &str, trust: Option<&TestCa>) -> Result<TlsFiles, TestCaError> {
        let key = KeyPair::generate()?;
        let mut params = CertificateParams::new(vec!["127.0.0.1".to_owned(), "localhost".to_owned()])?;
        params.distinguished_name.push(DnType::CommonName, common_name);
        params.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
        let cert = params.signed_by(&key, &self.issuer)?;
        let stem = format!("{}-{common_name}", self.name);
        let certificate = self.dir.join(format!("{stem}.pem"));
        let private_key = self.dir.join(format!("{stem}-key.pem"));
        write(&certificate, cert.pem())?;
        write(&private_key, key.serialize_pem())?;
        Ok(TlsFiles {
            ca: trust.unwrap_or(self).ca_file(),
            certificate,
            private_key,
        })
    }
}
