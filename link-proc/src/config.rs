//! The Zenoh configuration of a link: the given endpoints only (TCP or UDP), no scouting, and
//! the link's authentication when asked: TLS with mutual authentication (`--tls DIR`: TLS over
//! TCP, or QUIC over UDP), Zenoh's user-password authentication against an allow-list
//! (`--users FILE`), or both.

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
    /// An endpoint that is not `tcp/HOST:PORT` or `udp/HOST:PORT` (or, with `--tls`,
    /// `tls/HOST:PORT` or `quic/HOST:PORT`).
    #[error("endpoint `{0}`: expected tcp/HOST:PORT or udp/HOST:PORT (tls/ or quic/ with --tls)")]
    BadEndpoint(String),
    /// A `tls/` or `quic/` endpoint without a certificate directory.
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
    /// A `--users` file that cannot be read.
    #[error("--users {file}: {reason}")]
    UsersUnreadable {
        /// The file.
        file: String,
        /// The operating system's reason.
        reason: String,
    },
    /// A `--users` file with a line that is not `user:password`, or with no line at all.
    #[error("--users {file}:{line}: {reason} (expected one user:password a line; scripts/link-certs.sh makes them)")]
    BadUsers {
        /// The file.
        file: String,
        /// The line (1-based; the line after the last for an empty file).
        line: usize,
        /// What is wrong.
        reason: &'static str,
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

/// `--users FILE`: Zenoh's user-password authentication. Every line of FILE is a
/// `user:password` that this side lets in (its allow-list: a connecting peer must prove, by an
/// HMAC of a fresh nonce, that it knows one of them); the first line is this side's own, which
/// it presents when it connects. The password never crosses the network.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Users {
    /// The file (Zenoh reads it again as its dictionary).
    pub file: PathBuf,
    /// This side's user (the first line's).
    pub user: String,
    /// This side's password.
    pub password: String,
    /// How many users the file lets in.
    pub allowed: usize,
}

impl Users {
    /// Reads and checks `file` with Zenoh's own rules (trimmed lines, blank lines skipped,
    /// neither part empty).
    pub fn read(file: &Path) -> Result<Self, ConfigError> {
        let name = file.display().to_string();
        let text = std::fs::read_to_string(file)
            .map_err(|e| ConfigError::UsersUnreadable { file: name.clone(), reason: e.to_string() })?;
        let bad = |line: usize, reason: &'static str| ConfigError::BadUsers { file: name.clone(), line, reason };
        let mut own: Option<(String, String)> = None;
        let mut allowed = 0;
        for (i, l) in text.lines().enumerate() {
            let l = l.trim();
            if l.is_empty() {
                continue;
            }
            let (user, password) = l.split_once(':').ok_or_else(|| bad(i + 1, "no ':'"))?;
            let (user, password) = (user.trim(), password.trim());
            if user.is_empty() {
                return Err(bad(i + 1, "empty user"));
            }
            if password.is_empty() {
                return Err(bad(i + 1, "empty password"));
            }
            own.get_or_insert_with(|| (user.to_string(), password.to_string()));
            allowed += 1;
        }
        let (user, password) = own.ok_or_else(|| bad(text.lines().count() + 1, "no user"))?;
        Ok(Self { file: file.to_path_buf(), user, password, allowed })
    }
}

/// How a link authenticates its peer.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Security {
    /// TLS with mutual authentication.
    pub tls: Option<TlsFiles>,
    /// User-password authentication against an allow-list.
    pub users: Option<Users>,
}

impl Security {
    /// In words, for the log.
    pub fn describe(&self) -> String {
        match (&self.tls, &self.users) {
            (None, None) => "no authentication".into(),
            (Some(_), None) => "TLS (mutual)".into(),
            (None, Some(u)) => format!("user-password ({} allowed, as `{}`)", u.allowed, u.user),
            (Some(_), Some(u)) => format!("TLS (mutual) and user-password ({} allowed, as `{}`)", u.allowed, u.user),
        }
    }
}

/// The side, endpoints and authentication of a link, as `link-proc` and `zenoh-pingpong` take
/// them.
#[derive(clap::Args, Debug, Clone)]
// The side is one of --listen and --peer (a `#[group]` here would take every field in).
#[command(group(clap::ArgGroup::new("side").required(true).args(["listen", "peer"])))]
pub struct LinkOptions {
    /// Listen on this endpoint (repeatable): the side the other connects to. tcp/ or udp/
    /// (Zenoh's UDP link: no retransmission, a lost datagram is a lost sample).
    #[arg(long, value_name = "tcp|udp/ADDR:PORT")]
    pub listen: Vec<String>,
    /// Connect to this endpoint (repeatable); retried until the other side is there.
    #[arg(long, value_name = "tcp|udp/HOST:PORT")]
    pub peer: Vec<String>,
    /// TLS with mutual authentication: DIR holds ca.pem, cert.pem and key.pem
    /// (scripts/link-certs.sh makes them); a peer whose certificate the CA did not sign is
    /// refused. tcp/ endpoints become tls/ (TLS over TCP), udp/ ones quic/ (QUIC: TLS 1.3
    /// over UDP, reliable streams).
    #[arg(long, value_name = "DIR")]
    pub tls: Option<PathBuf>,
    /// User-password authentication (Zenoh's usrpwd): FILE has one `user:password` a line,
    /// the users this side lets in; the first is this side's own (scripts/link-certs.sh makes
    /// DIR/{plant,controller}/users). A peer that knows none of them is refused.
    #[arg(long, value_name = "FILE")]
    pub users: Option<PathBuf>,
}

impl LinkOptions {
    /// The endpoints, by side.
    pub fn endpoints(&self) -> Endpoints {
        if self.listen.is_empty() {
            Endpoints::Peer(self.peer.clone())
        } else {
            Endpoints::Listen(self.listen.clone())
        }
    }

    /// The authentication, its files read and checked.
    pub fn security(&self) -> Result<Security, ConfigError> {
        Ok(Security {
            tls: self.tls.as_deref().map(TlsFiles::in_dir).transpose()?,
            users: self.users.as_deref().map(Users::read).transpose()?,
        })
    }

    /// The checked Zenoh configuration, and the authentication it uses.
    #[cfg(feature = "zenoh")]
    pub fn zenoh(&self) -> Result<(zenoh::Config, Security), ConfigError> {
        self.zenoh_with(&[])
    }

    /// [`zenoh`](Self::zenoh) with the `PATH=JSON5` settings `own` over the link's (and
    /// [`ZENOH_SET_ENV`]'s over both).
    #[cfg(feature = "zenoh")]
    pub fn zenoh_with(&self, own: &[(&str, &str)]) -> Result<(zenoh::Config, Security), ConfigError> {
        let security = self.security()?;
        Ok((zenoh_config_with(&self.endpoints(), &security, own)?, security))
    }
}

/// A checked Zenoh endpoint in the protocol the link runs: `PROTO/HOST:PORT` with PROTO one of
/// `tcp`, `udp` (no TLS), `tls`, `quic` (TLS), made by [`endpoint`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoint(String);

impl Endpoint {
    /// Its text, as Zenoh's configuration takes it.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Display for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// Checks an endpoint and gives it the protocol the link runs. Without TLS, `tcp/` or `udp/`
/// as given. With TLS, over TCP `tls/` (a `tcp/` one is turned into `tls/` on the same
/// address) and over UDP `quic/` (a `udp/` one is turned into `quic/`).
pub fn endpoint(given: &str, tls: bool) -> Result<Endpoint, ConfigError> {
    let (proto, addr) = given.split_once('/').ok_or_else(|| ConfigError::BadEndpoint(given.to_string()))?;
    let (host, port) = addr.rsplit_once(':').ok_or_else(|| ConfigError::BadEndpoint(given.to_string()))?;
    if host.is_empty() || port.parse::<u16>().is_err() {
        return Err(ConfigError::BadEndpoint(given.to_string()));
    }
    match (proto, tls) {
        ("tcp" | "udp", false) => Ok(Endpoint(given.to_string())),
        ("tcp" | "tls", true) => Ok(Endpoint(format!("tls/{addr}"))),
        ("udp" | "quic", true) => Ok(Endpoint(format!("quic/{addr}"))),
        ("tls" | "quic", false) => Err(ConfigError::TlsWithoutCertificates(given.to_string())),
        _ => Err(ConfigError::BadEndpoint(given.to_string())),
    }
}

fn json_str(s: &str) -> String {
    serde_json::Value::String(s.to_string()).to_string()
}

fn json_path(p: &Path) -> String {
    json_str(&p.display().to_string())
}

/// Batches in Zenoh's real-time queue (its most; the default is 2): every sample of the link
/// is one batch (batching off), and a torque, its diagnostics and a heartbeat can be waiting at
/// once while Zenoh's sending task is not running, on a loaded machine for more than the
/// `wait_before_drop` after which a dropping sample is dropped.
pub const REAL_TIME_QUEUE: usize = 16;

/// The Zenoh configuration (JSON5 text) of a link: a peer that listens on or connects to the
/// given endpoints only, multicast scouting and gossip off, no timestamps or admin space,
/// batching off and room for [`REAL_TIME_QUEUE`] samples at real-time priority;
/// with TLS, mutual authentication (the peer's certificate must be signed by the CA; names
/// are not checked, the CA is the trust domain); with users, user-password authentication.
pub fn zenoh_json(endpoints: &Endpoints, security: &Security) -> Result<String, ConfigError> {
    let tls = security.tls.as_ref();
    let fix = |list: &[String]| -> Result<Vec<Endpoint>, ConfigError> {
        list.iter().map(|e| endpoint(e, tls.is_some())).collect()
    };
    let (listen, connect) = match endpoints {
        Endpoints::Listen(l) => (fix(l)?, Vec::new()),
        Endpoints::Peer(p) => (Vec::new(), fix(p)?),
    };
    let list = |v: &[Endpoint]| v.iter().map(|e| json_str(e.as_str())).collect::<Vec<_>>().join(", ");
    let tls_block = tls.map_or_else(String::new, |f| {
        format!(
            r#", tls: {{ root_ca_certificate: {ca}, listen_private_key: {key}, listen_certificate: {cert},
                   connect_private_key: {key}, connect_certificate: {cert}, enable_mtls: true,
                   verify_name_on_connect: false }}"#,
            ca = json_path(&f.ca),
            key = json_path(&f.key),
            cert = json_path(&f.cert)
        )
    });
    let auth_block = security.users.as_ref().map_or_else(String::new, |u| {
        format!(
            r#",
               auth: {{ usrpwd: {{ user: {user}, password: {password}, dictionary_file: {file} }} }}"#,
            user = json_str(&u.user),
            password = json_str(&u.password),
            file = json_path(&u.file)
        )
    });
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
  transport: {{ link: {{ tx: {{ queue: {{ size: {{ real_time: {REAL_TIME_QUEUE} }}, batching: {{ enabled: false }} }} }}{tls_block} }}{auth_block} }}
}}"#,
        listen = list(&listen),
        connect = list(&connect),
    ))
}

/// The environment variable with Zenoh settings over the link's own, for measuring transport
/// options: `PATH=JSON5` pairs separated by `;` (`transport/unicast/lowlatency=true;
/// transport/unicast/qos/enabled=false`), applied in order to the configuration of
/// [`zenoh_json`] by `link-proc` and `zenoh-pingpong` alike.
pub const ZENOH_SET_ENV: &str = "TSM_LINK_ZENOH_SET";

/// The `PATH=JSON5` pairs of [`ZENOH_SET_ENV`]'s value `text`.
pub fn zenoh_settings(text: &str) -> Result<Vec<(String, String)>, ConfigError> {
    text.split(';')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.split_once('=')
                .map(|(k, v)| (k.trim().to_string(), v.trim().to_string()))
                .ok_or_else(|| ConfigError::Zenoh(format!("{ZENOH_SET_ENV}: `{s}` is not PATH=JSON5")))
        })
        .collect()
}

/// The Zenoh configuration of a link, parsed, with the settings of [`ZENOH_SET_ENV`] over it.
#[cfg(feature = "zenoh")]
pub fn zenoh_config(endpoints: &Endpoints, security: &Security) -> Result<zenoh::Config, ConfigError> {
    zenoh_config_with(endpoints, security, &[])
}

/// [`zenoh_config`] with the `PATH=JSON5` settings `own` applied before those of
/// [`ZENOH_SET_ENV`].
#[cfg(feature = "zenoh")]
pub fn zenoh_config_with(
    endpoints: &Endpoints,
    security: &Security,
    own: &[(&str, &str)],
) -> Result<zenoh::Config, ConfigError> {
    let text = zenoh_json(endpoints, security)?;
    let mut config = zenoh::Config::from_json5(&text).map_err(|e| ConfigError::Zenoh(e.to_string()))?;
    for (key, value) in own {
        config.insert_json5(key, value).map_err(|e| ConfigError::Zenoh(format!("{key}={value}: {e}")))?;
    }
    if let Ok(set) = std::env::var(ZENOH_SET_ENV) {
        for (key, value) in zenoh_settings(&set)? {
            config
                .insert_json5(&key, &value)
                .map_err(|e| ConfigError::Zenoh(format!("{ZENOH_SET_ENV}: {key}={value}: {e}")))?;
        }
    }
    Ok(config)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_checked_and_take_the_links_protocol() {
        assert_eq!(endpoint("tcp/10.0.0.1:7447", false).unwrap().as_str(), "tcp/10.0.0.1:7447");
        assert_eq!(endpoint("tcp/10.0.0.1:7447", true).unwrap().as_str(), "tls/10.0.0.1:7447");
        assert_eq!(endpoint("tls/10.0.0.1:7447", true).unwrap().as_str(), "tls/10.0.0.1:7447");
        assert!(matches!(endpoint("tls/10.0.0.1:7447", false), Err(ConfigError::TlsWithoutCertificates(_))));
        assert_eq!(endpoint("udp/10.0.0.1:7447", false).unwrap().as_str(), "udp/10.0.0.1:7447");
        assert_eq!(endpoint("udp/10.0.0.1:7447", true).unwrap().as_str(), "quic/10.0.0.1:7447");
        assert_eq!(endpoint("quic/10.0.0.1:7447", true).unwrap().as_str(), "quic/10.0.0.1:7447");
        assert!(matches!(endpoint("quic/10.0.0.1:7447", false), Err(ConfigError::TlsWithoutCertificates(_))));
        assert!(matches!(endpoint("ws/10.0.0.1:7447", false), Err(ConfigError::BadEndpoint(_))));
        assert!(matches!(endpoint("udp/10.0.0.1:x", false), Err(ConfigError::BadEndpoint(_))));
        assert!(matches!(endpoint("tcp/10.0.0.1", false), Err(ConfigError::BadEndpoint(_))));
        assert!(matches!(endpoint("10.0.0.1:7447", false), Err(ConfigError::BadEndpoint(_))));
        assert!(matches!(endpoint("tcp/:7447", false), Err(ConfigError::BadEndpoint(_))));
    }

    fn scratch(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("link-proc-cfg-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_users_file_is_an_allow_list_whose_first_line_is_ours() {
        let dir = scratch("users");
        let f = dir.join("users");
        std::fs::write(&f, "\n  plant : p1 \ncontroller:c:2\n\n").unwrap();
        let u = Users::read(&f).unwrap();
        assert_eq!((u.user.as_str(), u.password.as_str(), u.allowed), ("plant", "p1", 2));
        let cases: [(&str, usize, &str); 4] = [
            ("plant:p\nnocolon\n", 2, "no ':'"),
            (":p\n", 1, "empty user"),
            ("a:p\nb: \n", 2, "empty password"),
            ("\n\n", 3, "no user"),
        ];
        for (text, line, reason) in cases {
            std::fs::write(&f, text).unwrap();
            assert_eq!(
                Users::read(&f),
                Err(ConfigError::BadUsers { file: f.display().to_string(), line, reason }),
                "{text:?}"
            );
        }
        assert!(matches!(Users::read(&dir.join("absent")), Err(ConfigError::UsersUnreadable { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[cfg(feature = "zenoh")]
    #[test]
    fn zenoh_settings_are_path_value_pairs() {
        assert_eq!(
            zenoh_settings(" transport/unicast/lowlatency=true; transport/unicast/qos = {enabled: false};").unwrap(),
            [
                ("transport/unicast/lowlatency".to_string(), "true".to_string()),
                ("transport/unicast/qos".to_string(), "{enabled: false}".to_string())
            ]
        );
        assert!(zenoh_settings("").unwrap().is_empty());
        assert!(matches!(zenoh_settings("a=1;lowlatency"), Err(ConfigError::Zenoh(_))));
        let mut c = zenoh_config(&Endpoints::Listen(vec!["tcp/127.0.0.1:7447".into()]), &Security::default()).unwrap();
        for (k, v) in zenoh_settings("transport/unicast/lowlatency=true;transport/unicast/qos/enabled=false").unwrap() {
            c.insert_json5(&k, &v).unwrap();
        }
        assert_eq!(c.get_json("transport/unicast/lowlatency").unwrap(), "true");
    }

    /// A side's own settings go over the link's (the plant's side in a process: no wait
    /// before a state is dropped; Zenoh's default is 1000 µs).
    #[cfg(feature = "zenoh")]
    #[test]
    fn own_settings_go_over_the_links() {
        let key = "transport/link/tx/queue/congestion_control/drop/wait_before_drop";
        let e = Endpoints::Listen(vec!["tcp/127.0.0.1:7447".into()]);
        let plain = zenoh_config(&e, &Security::default()).unwrap();
        assert_eq!(plain.get_json(key).unwrap(), "1000");
        let own = zenoh_config_with(&e, &Security::default(), &[crate::inprocess::PLANT_WAIT_BEFORE_DROP]).unwrap();
        assert_eq!(own.get_json(key).unwrap(), "0");
        assert!(matches!(
            zenoh_config_with(&e, &Security::default(), &[("no/such/key", "1")]),
            Err(ConfigError::Zenoh(_))
        ));
    }

    #[cfg(feature = "zenoh")]
    #[test]
    fn the_configuration_parses_and_has_no_scouting() {
        let none = Security::default();
        let c = zenoh_config(&Endpoints::Listen(vec!["tcp/127.0.0.1:7447".into()]), &none).unwrap();
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(c.get_json("scouting/gossip/enabled").unwrap(), "false");
        assert_eq!(c.get_json("transport/auth/usrpwd/user").unwrap(), "null");
        assert_eq!(c.get_json("transport/link/tx/queue/batching/enabled").unwrap(), "false");
        assert_eq!(c.get_json("transport/link/tx/queue/size/real_time").unwrap(), REAL_TIME_QUEUE.to_string());
        let c = zenoh_config(&Endpoints::Peer(vec!["udp/127.0.0.1:7447".into()]), &none).unwrap();
        let connect = c.get_json("connect/endpoints").unwrap();
        assert!(connect.contains("\"udp/127.0.0.1:7447\""), "{connect}");
        let dir = scratch("tls");
        for f in ["ca.pem", "cert.pem", "key.pem"] {
            std::fs::write(dir.join(f), "x").unwrap();
        }
        std::fs::write(dir.join("users"), "controller:s3cr\"et\nplant:p\n").unwrap();
        let security = Security {
            tls: Some(TlsFiles::in_dir(&dir).unwrap()),
            users: Some(Users::read(&dir.join("users")).unwrap()),
        };
        let text = zenoh_json(&Endpoints::Peer(vec!["tcp/127.0.0.1:7447".into()]), &security).unwrap();
        assert!(text.contains("\"tls/127.0.0.1:7447\""), "{text}");
        assert!(text.contains("enable_mtls: true"), "{text}");
        let quic = zenoh_json(&Endpoints::Listen(vec!["udp/127.0.0.1:7447".into()]), &security).unwrap();
        assert!(quic.contains("\"quic/127.0.0.1:7447\""), "{quic}");
        zenoh::Config::from_json5(&quic).unwrap();
        let c = zenoh::Config::from_json5(&text).unwrap();
        assert_eq!(c.get_json("transport/auth/usrpwd/user").unwrap(), "\"controller\"");
        assert_eq!(c.get_json("transport/auth/usrpwd/password").unwrap(), "\"s3cr\\\"et\"");
        assert_eq!(c.get_json("transport/auth/usrpwd/dictionary_file").unwrap(), json_path(&dir.join("users")));
        std::fs::remove_file(dir.join("key.pem")).unwrap();
        assert!(matches!(TlsFiles::in_dir(&dir), Err(ConfigError::MissingCertificate { file: "key.pem", .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
