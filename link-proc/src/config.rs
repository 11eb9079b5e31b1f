//! The Zenoh configuration of a link: the given endpoints only, no scouting, TLS when asked.

use std::path::{Path, PathBuf};

/// Where this side of the link is reached or reaches the other.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Endpoints {
    /// Listen on these endpoints (the side the other connects to).
    Listen(Vec<String>),
    /// Connect to these endpoints.
    Peer(Vec<String>),
}

/// What is wrong with a link's configuration (exit 2).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ConfigError {
    /// An endpoint that is not `tcp/HOST:PORT` (or `tls/HOST:PORT`).
    #[error("endpoint `{0}`: expected tcp/HOST:PORT (or tls/HOST:PORT with --tls)")]
    BadEndpoint(String),
    /// A `tls/` endpoint without a certificate directory.
    #[error("endpoint `{0}` is TLS but no --tls DIR was given")]
    TlsWithoutCertificates(String),
    /// A certificate file that is missing.
    #[error("--tls {dir}: missing {file} (make the files with scripts/link-certs.sh)")]
    MissingCertificate {
        /// The directory.
        dir: String,
        /// The file.
        file: &'static str,
    },
    /// Zenoh refused the configuration.
    #[error("zenoh configuration: {0}")]
    Zenoh(String),
}

/// The files of `--tls DIR`: the CA that signs both sides, this side's certificate and key.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TlsFiles {
    /// `DIR/ca.pem`.
    pub ca: PathBuf,
    /// `DIR/cert.pem`.
    pub cert: PathBuf,
    /// `DIR/key.pem`.
    pub key: PathBuf,
}

impl TlsFiles {
    /// The files in `dir`, which must all exist.
    pub fn in_dir(dir: &Path) -> Result<Self, ConfigError> {
        let f = |file: &'static str| {
            let p = dir.join(file);
            if p.is_file() {
                Ok(p)
            } else {
                Err(ConfigError::MissingCertificate { dir: dir.display().to_string(), file })
            }
        };
        Ok(Self { ca: f("ca.pem")?, cert: f("cert.pem")?, key: f("key.pem")? })
    }
}

/// Checks an endpoint and gives it the protocol the link runs: `tls/` with TLS (a `tcp/` one
/// is turned into `tls/` on the same address), `tcp/` without.
pub fn endpoint(given: &str, tls: bool) -> Result<String, ConfigError> {
    let (proto, addr) = given.split_once('/').ok_or_else(|| ConfigError::BadEndpoint(given.to_string()))?;
    let (host, port) = addr.rsplit_once(':').ok_or_else(|| ConfigError::BadEndpoint(given.to_string()))?;
    if host.is_empty() || port.parse::<u16>().is_err() {
        return Err(ConfigError::BadEndpoint(given.to_string()));
    }
    match (proto, tls) {
        ("tcp", false) => Ok(given.to_string()),
        ("tcp" | "tls", true) => Ok(format!("tls/{addr}")),
        ("tls", false) => Err(ConfigError::TlsWithoutCertificates(given.to_string())),
        _ => Err(ConfigError::BadEndpoint(given.to_string())),
    }
}

fn json_str(s: &str) -> String {
    serde_json::Value::String(s.to_string()).to_string()
}

/// The Zenoh configuration (JSON5 text) of a link: a peer that listens on or connects to the
/// given endpoints only, multicast scouting and gossip off, no timestamps or admin space, and
/// with `tls` TLS with mutual authentication (the peer's certificate must be signed by the CA;
/// names are not checked, the CA is the trust domain).
pub fn zenoh_json(endpoints: &Endpoints, tls: Option<&TlsFiles>) -> Result<String, ConfigError> {
    let fix = |list: &[String]| -> Result<Vec<String>, ConfigError> {
        list.iter().map(|e| endpoint(e, tls.is_some())).collect()
    };
    let (listen, connect) = match endpoints {
        Endpoints::Listen(l) => (fix(l)?, Vec::new()),
        Endpoints::Peer(p) => (Vec::new(), fix(p)?),
    };
    let list = |v: &[String]| v.iter().map(|s| json_str(s)).collect::<Vec<_>>().join(", ");
    let tls_block = match tls {
        None => String::new(),
        Some(f) => {
            let p = |p: &Path| json_str(&p.display().to_string());
            format!(
                r#", tls: {{ root_ca_certificate: {ca}, listen_private_key: {key}, listen_certificate: {cert},
                   connect_private_key: {key}, connect_certificate: {cert}, enable_mtls: true,
                   verify_name_on_connect: false }}"#,
                ca = p(&f.ca),
                key = p(&f.key),
                cert = p(&f.cert)
            )
        }
    };
    // A connecting side retries for ever (the other side may start later); the listening side
    // takes what comes.
    Ok(format!(
        r#"{{
  mode: "peer",
  listen: {{ endpoints: [{listen}] }},
  connect: {{ endpoints: [{connect}], timeout_ms: -1, exit_on_failure: false,
             retry: {{ period_init_ms: 100, period_max_ms: 500, period_increase_factor: 1.5 }} }},
  scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }},
  timestamping: {{ enabled: {{ router: false, peer: false, client: false }} }},
  adminspace: {{ enabled: false }},
  transport: {{ link: {{ tx: {{ queue: {{ batching: {{ enabled: false }} }} }}{tls_block} }} }}
}}"#,
        listen = list(&listen),
        connect = list(&connect),
    ))
}

/// The Zenoh configuration of a link, parsed.
#[cfg(feature = "zenoh")]
pub fn zenoh_config(endpoints: &Endpoints, tls: Option<&TlsFiles>) -> Result<zenoh::Config, ConfigError> {
    let text = zenoh_json(endpoints, tls)?;
    zenoh::Config::from_json5(&text).map_err(|e| ConfigError::Zenoh(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_checked_and_take_the_links_protocol() {
        assert_eq!(endpoint("tcp/10.0.0.1:7447", false).unwrap(), "tcp/10.0.0.1:7447");
        assert_eq!(endpoint("tcp/10.0.0.1:7447", true).unwrap(), "tls/10.0.0.1:7447");
        assert_eq!(endpoint("tls/10.0.0.1:7447", true).unwrap(), "tls/10.0.0.1:7447");
        assert!(matches!(endpoint("tls/10.0.0.1:7447", false), Err(ConfigError::TlsWithoutCertificates(_))));
        assert!(matches!(endpoint("udp/10.0.0.1:7447", false), Err(ConfigError::BadEndpoint(_))));
        assert!(matches!(endpoint("tcp/10.0.0.1", false), Err(ConfigError::BadEndpoint(_))));
        assert!(matches!(endpoint("10.0.0.1:7447", false), Err(ConfigError::BadEndpoint(_))));
        assert!(matches!(endpoint("tcp/:7447", false), Err(ConfigError::BadEndpoint(_))));
    }

    #[cfg(feature = "zenoh")]
    #[test]
    fn the_configuration_parses_and_has_no_scouting() {
        let c = zenoh_config(&Endpoints::Listen(vec!["tcp/127.0.0.1:7447".into()]), None).unwrap();
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(c.get_json("scouting/gossip/enabled").unwrap(), "false");
        let dir = std::env::temp_dir().join(format!("link-proc-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for f in ["ca.pem", "cert.pem", "key.pem"] {
            std::fs::write(dir.join(f), "x").unwrap();
        }
        let files = TlsFiles::in_dir(&dir).unwrap();
        let text = zenoh_json(&Endpoints::Peer(vec!["tcp/127.0.0.1:7447".into()]), Some(&files)).unwrap();
        assert!(text.contains("\"tls/127.0.0.1:7447\""), "{text}");
        assert!(text.contains("enable_mtls: true"), "{text}");
        zenoh::Config::from_json5(&text).unwrap();
        std::fs::remove_file(dir.join("key.pem")).unwrap();
        assert!(matches!(TlsFiles::in_dir(&dir), Err(ConfigError::MissingCertificate { file: "key.pem", .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
