//! The Zenoh session configuration of every ropeline session: the endpoints it listens on and
//! connects to, and, beyond loopback, TLS with client certificates and access control.
//!
//! Every session is a peer with multicast scouting and gossip off, so it only talks to the
//! endpoints it is given; connections that fail or drop are retried in the background; messages are
//! reassembled up to [`MAX_BUS_MESSAGE_BYTES`]. This module only writes the configuration (JSON5,
//! which Zenoh parses); opening sessions is the stages' business.
//!
//! # Security
//!
//! With [`TlsFiles`] every link is TLS with *mutual* authentication: the listener presents its
//! certificate and requires one from each peer, both signed by the given CA, so a client without a
//! certificate from that CA cannot connect at all. [`AccessControl`] then decides, per peer, which
//! messages on which keys pass: [`AccessControl::AllowClients`] lets only the peers whose
//! certificate common name is listed exchange anything on the ropeline key space (everything else
//! is denied), and [`AccessControl::ZenohRules`] takes Zenoh's own `access_control` section for
//! finer rules (who may query `execute`, who may only subscribe).

use std::path::{Path, PathBuf};

use crate::bus::KEY_PREFIX;

/// The default endpoint a robot node listens on.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// The largest message a ropeline session reassembles: a 4K RGB image and its depth image fit
/// with room to spare; Zenoh's own default (1 GiB) would let one peer make another allocate that
/// much for a single message.
pub const MAX_BUS_MESSAGE_BYTES: usize = 64 << 20;

/// The largest access-control section accepted (Zenoh's rules for a lab fit in a few kilobytes).
pub const MAX_ACL_BYTES: usize = 1 << 20;

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LinkConfigError {
    #[error("access-control rules: {0}")]
    BadRules(String),
    #[error(
        "endpoint {0:?} is not a TLS endpoint although TLS is configured; write it as tls/HOST:PORT \
         (plain tcp/ links would bypass the certificates)"
    )]
    PlainEndpointWithTls(String),
    #[error("endpoint {0:?} is TLS but no certificates are configured; give --tls-ca, --tls-cert and --tls-key")]
    TlsEndpointWithoutTls(String),
    #[error(
        "access control by certificate name needs TLS: give --tls-ca, --tls-cert and --tls-key \
         (a plain TCP peer has no certificate name)"
    )]
    AccessControlWithoutTls,
    #[error("certificate common name {0:?} must be non-empty printable text without quotes")]
    BadCommonName(String),
}

/// The certificate files of a TLS link, PEM, by path.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct TlsFiles {
    /// The CA that signs every peer's certificate (the listener checks clients against it, clients
    /// check the listener).
    pub ca: PathBuf,
    /// The session's certificate, signed by the CA. A listener's must name the address it is
    /// reached at (an IP or DNS subject alternative name).
    pub certificate: PathBuf,
    /// The session's private key.
    pub private_key: PathBuf,
}

/// Who may exchange messages with the session.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum AccessControl {
    /// Every connected peer (on loopback, or behind TLS: every peer with a certificate of the CA).
    #[default]
    Open,
    /// Only the peers whose TLS certificate's common name is listed may put, subscribe, query or
    /// reply on the ropeline key space; everything else is denied.
    AllowClients(Vec<String>),
    /// Zenoh's `access_control` section, JSON5, as read from a file (see Zenoh's documentation:
    /// `enabled`, `default_permission`, `rules`, `subjects`, `policies`).
    ZenohRules(String),
}

impl AccessControl {
    /// Zenoh's `access_control` section, as text (JSON5), checked for size and shape; Zenoh
    /// checks the rules themselves when the session opens.
    pub fn zenoh_rules(text: String) -> Result<Self, LinkConfigError> {
        if text.len() > MAX_ACL_BYTES {
            return Err(LinkConfigError::BadRules(format!(
                "{} bytes is more than the {MAX_ACL_BYTES} allowed",
                text.len()
            )));
        }
        if !text.trim_start().starts_with('{') {
            return Err(LinkConfigError::BadRules(
                "must be one JSON5 object, Zenoh's access_control section".into(),
            ));
        }
        Ok(Self::ZenohRules(text))
    }

    fn json5(&self) -> Result<Option<String>, LinkConfigError> {
        match self {
            Self::Open => Ok(None),
            Self::ZenohRules(text) => Ok(Some(text.clone())),
            Self::AllowClients(names) => {
                if names.is_empty() {
                    return Err(LinkConfigError::BadCommonName(String::new()));
                }
                for name in names {
                    let printable = !name.is_empty() && name.chars().all(|c| !c.is_control() && c != '"' && c != '\\');
                    if !printable {
                        return Err(LinkConfigError::BadCommonName(name.clone()));
                    }
                }
                let names = serde_json::to_string(names).unwrap_or_else(|_| "[]".into());
                Ok(Some(format!(
                    r#"{{
    enabled: true,
    default_permission: "deny",
    rules: [{{ id: "ropeline_keys", key_exprs: ["{KEY_PREFIX}/**"], flows: ["ingress", "egress"], permission: "allow",
      messages: ["put", "delete", "declare_subscriber", "query", "declare_queryable", "reply", "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"] }}],
    subjects: [{{ id: "allowed_clients", cert_common_names: {names} }}],
    policies: [{{ rules: ["ropeline_keys"], subjects: ["allowed_clients"] }}],
  }}"#
                )))
            }
        }
    }
}

/// One session's links: where it listens, where it connects, and how the links are secured.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct LinkConfig {
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    pub tls: Option<TlsFiles>,
    pub access: AccessControl,
}

impl LinkConfig {
    /// Plain links to the given endpoints (loopback in tests and by default).
    pub fn plain(listen: &[String], connect: &[String]) -> Self {
        Self {
            listen: listen.to_vec(),
            connect: connect.to_vec(),
            ..Self::default()
        }
    }

    /// The Zenoh configuration, JSON5. Checks that TLS, endpoints and access control agree (Zenoh
    /// reads the certificate files when the session opens).
    pub fn zenoh_json5(&self) -> Result<String, LinkConfigError> {
        self.check()?;
        let mut json = base_json5(&self.listen, &self.connect, self.tls.as_ref());
        if let Some(acl) = self.access.json5()? {
            json.push_str(&format!("  access_control: {acl},\n"));
        }
        json.push('}');
        Ok(json)
    }

    fn check(&self) -> Result<(), LinkConfigError> {
        let endpoints = self.listen.iter().chain(&self.connect);
        match &self.tls {
            Some(_) => {
                if let Some(plain) = endpoints.clone().find(|e| !is_tls_endpoint(e)) {
                    return Err(LinkConfigError::PlainEndpointWithTls(plain.clone()));
                }
                Ok(())
            }
            None => {
                if let Some(tls) = endpoints.clone().find(|e| is_tls_endpoint(e)) {
                    return Err(LinkConfigError::TlsEndpointWithoutTls(tls.clone()));
                }
                if matches!(self.access, AccessControl::AllowClients(_)) {
                    return Err(LinkConfigError::AccessControlWithoutTls);
                }
                Ok(())
            }
        }
    }

    /// The listening endpoints that are neither TLS nor on loopback: reachable from other machines
    /// with no authentication, which deserves a warning.
    pub fn exposed_plain_endpoints(&self) -> Vec<&str> {
        self.listen
            .iter()
            .filter(|e| !is_tls_endpoint(e) && !is_loopback_endpoint(e))
            .map(String::as_str)
            .collect()
    }
}

fn is_tls_endpoint(endpoint: &str) -> bool {
    endpoint.starts_with("tls/")
}

/// Whether `proto/host:port[#…]` names a loopback host (127.0.0.0/8, `::1`, `localhost`).
fn is_loopback_endpoint(endpoint: &str) -> bool {
    let address = endpoint.split_once('/').map_or(endpoint, |(_, rest)| rest);
    let address = address.split(['#', '?']).next().unwrap_or(address);
    let host = match address.rsplit_once(':') {
        Some((host, _port)) => host.trim_start_matches('[').trim_end_matches(']'),
        None => address,
    };
    host == "localhost" || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// A plain session's configuration (no TLS, no access control), for tests and loopback tools.
pub fn zenoh_config_json5(listen: &[String], connect: &[String]) -> String {
    let mut json = base_json5(listen, connect, None);
    json.push('}');
    json
}

/// Every setting but the closing brace, so that sections can follow.
fn base_json5(listen: &[String], connect: &[String], tls: Option<&TlsFiles>) -> String {
    let listen = serde_json::to_string(listen).unwrap_or_else(|_| "[]".into());
    let connect = serde_json::to_string(connect).unwrap_or_else(|_| "[]".into());
    let tls = tls.map(tls_json5).unwrap_or_default();
    format!(
        r#"{{
  mode: "peer",
  listen: {{ endpoints: {listen} }},
  connect: {{ endpoints: {connect}, timeout_ms: 0, exit_on_failure: false, retry: {{ period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2 }} }},
  scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }},
  transport: {{ link: {{ rx: {{ max_message_size: {MAX_BUS_MESSAGE_BYTES} }}{tls} }} }},
"#
    )
}

/// Zenoh's `transport.link.tls` entries: the same certificate for listening and connecting (a
/// peer may do both), client certificates required, the listener's name checked on connect.
fn tls_json5(tls: &TlsFiles) -> String {
    let path = |p: &Path| serde_json::to_string(&p.to_string_lossy()).unwrap_or_else(|_| "\"\"".into());
    let (ca, cert, key) = (path(&tls.ca), path(&tls.certificate), path(&tls.private_key));
    format!(
        ", tls: {{ root_ca_certificate: {ca}, listen_certificate: {cert}, listen_private_key: {key}, \
         connect_certificate: {cert}, connect_private_key: {key}, enable_mtls: true, verify_name_on_connect: true }}"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn endpoints(list: &[&str]) -> Vec<String> {
        list.iter().map(|s| (*s).to_owned()).collect()
    }

    #[test]
    fn only_plain_endpoints_off_loopback_are_exposed() {
        let config = LinkConfig::plain(
            &endpoints(&[
                "tcp/127.0.0.1:7447",
                "tcp/127.3.0.1:7447",
                "tcp/[::1]:7447",
                "tcp/localhost:7447",
                "tcp/0.0.0.0:7447",
                "tcp/192.168.1.20:7447",
                "tcp/robot.lab:7447",
                "tls/robot.lab:7447",
            ]),
            &[],
        );
        assert_eq!(
            config.exposed_plain_endpoints(),
            vec!["tcp/0.0.0.0:7447", "tcp/192.168.1.20:7447", "tcp/robot.lab:7447"]
        );
    }

    #[test]
    fn tls_and_endpoints_must_agree() {
        let tls = TlsFiles {
            ca: "/nonexistent/ca.pem".into(),
            certificate: "/nonexistent/c.pem".into(),
            private_key: "/nonexistent/k.pem".into(),
        };
        let mut config = LinkConfig::plain(&endpoints(&["tcp/127.0.0.1:1"]), &[]);
        config.tls = Some(tls);
        assert!(
            matches!(config.zenoh_json5(), Err(LinkConfigError::PlainEndpointWithTls(e)) if e == "tcp/127.0.0.1:1")
        );
        config.listen = endpoints(&["tls/127.0.0.1:1"]);
        assert!(config.zenoh_json5().unwrap().contains("/nonexistent/ca.pem"));

        let plain = LinkConfig::plain(&[], &endpoints(&["tls/127.0.0.1:1"]));
        assert!(matches!(
            plain.zenoh_json5(),
            Err(LinkConfigError::TlsEndpointWithoutTls(_))
        ));
        let acl = LinkConfig {
            access: AccessControl::AllowClients(vec!["collector".into()]),
            ..LinkConfig::plain(&endpoints(&["tcp/127.0.0.1:1"]), &[])
        };
        assert_eq!(acl.zenoh_json5(), Err(LinkConfigError::AccessControlWithoutTls));
    }

    #[test]
    fn the_configuration_names_the_certificates_and_the_allowed_clients() {
        let dir = PathBuf::from("/etc/ropeline/certs");
        let config = LinkConfig {
            listen: endpoints(&["tls/127.0.0.1:9"]),
            connect: vec![],
            tls: Some(TlsFiles {
                ca: dir.join("ca.pem"),
                certificate: dir.join("c.pem"),
                private_key: dir.join("k.pem"),
            }),
            access: AccessControl::AllowClients(vec!["collector".into(), "eval".into()]),
        };
        let json = config.zenoh_json5().unwrap();
        assert!(
            json.contains(&format!("root_ca_certificate: \"{}\"", dir.join("ca.pem").display())),
            "{json}"
        );
        assert!(json.contains("enable_mtls: true"), "{json}");
        assert!(json.contains(r#"cert_common_names: ["collector","eval"]"#), "{json}");
        assert!(json.contains(r#"default_permission: "deny""#), "{json}");
        assert!(json.contains("multicast: { enabled: false }"), "{json}");
        let bad = LinkConfig {
            access: AccessControl::AllowClients(vec!["a\"b".into()]),
            ..config
        };
        assert!(matches!(bad.zenoh_json5(), Err(LinkConfigError::BadCommonName(_))));
    }

    #[test]
    fn zenoh_rules_are_bounded_and_must_be_an_object() {
        assert!(matches!(
            AccessControl::zenoh_rules("[1, 2]".into()),
            Err(LinkConfigError::BadRules(_))
        ));
        let huge = format!("{{{}}}", " ".repeat(MAX_ACL_BYTES));
        assert!(
            AccessControl::zenoh_rules(huge)
                .unwrap_err()
                .to_string()
                .contains("more than")
        );
        assert_eq!(
            AccessControl::zenoh_rules("{ enabled: true }".into()).unwrap(),
            AccessControl::ZenohRules("{ enabled: true }".into())
        );
    }
}
