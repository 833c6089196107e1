//! The client side of the gRPC API: how `relabel --server`, the load
//! generator and the tests reach a plpp server. One [`Connector`] holds
//! what every channel to the server shares: TLS trust for `https://`
//! addresses (a CA file, or the system's roots), the bearer token (read
//! from a token file by the server's own reader, so a file that serves the
//! server serves its clients: blank lines and `#` comments are skipped the
//! same way), the message size limit and the channel's timeouts.

use std::path::{Path, PathBuf};
use std::time::Duration;

use tonic::metadata::AsciiMetadataValue;
use tonic::service::interceptor::InterceptedService;
use tonic::service::Interceptor;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};

use super::proto::plpp_client::PlppClient;
use crate::error::{Error, Result};

/// Largest message either way by default (a raw KITTI stereo pair is
/// about 3 MB; the server's own default limit is the same).
pub const DEFAULT_MAX_MESSAGE: usize = 64 << 20;

/// A Plpp client whose every call carries the connector's bearer token.
pub type Client = PlppClient<InterceptedService<Channel, Bearer>>;

/// What every channel to a server shares.
#[derive(Clone, Debug)]
pub struct ClientSettings {
    /// CA certificate (PEM) that `https://` servers' certificates chain
    /// to; without it, the system's CA certificates.
    pub tls_ca: Option<PathBuf>,
    /// Bearer token sent with every call.
    pub token: Option<String>,
    /// Largest message either way (bytes).
    pub max_message: usize,
    /// How long connecting may take; without it, as long as the system's.
    pub connect_timeout: Option<Duration>,
    /// Each call's limit on the channel, whatever deadline the call asks.
    pub timeout: Option<Duration>,
}

impl Default for ClientSettings {
    fn default() -> Self {
        ClientSettings {
            tls_ca: None,
            token: None,
            max_message: DEFAULT_MAX_MESSAGE,
            connect_timeout: None,
            timeout: None,
        }
    }
}

/// The token a client sends, from a token file in the server's format
/// (one token a line, blank lines and `#` comments skipped, each checked
/// as the server checks it): the first one, so that a client and a server
/// can read the same file.
pub fn read_token_file(path: &Path) -> Result<String> {
    let first = super::auth::read_tokens(path)?.swap_remove(0);
    // read_tokens admits printable ASCII only, so this never replaces bytes
    Ok(String::from_utf8_lossy(&first).into_owned())
}

/// Adds `authorization: Bearer <token>` to every call, when there is a
/// token.
#[derive(Clone, Debug, Default)]
pub struct Bearer(Option<AsciiMetadataValue>);

impl Bearer {
    /// The header for `token` (surrounding white space trimmed), checked
    /// once here rather than at every call.
    pub fn new(token: Option<&str>) -> Result<Self> {
        token
            .map(|t| {
                format!("Bearer {}", t.trim())
                    .parse()
                    .map_err(|_| Error::invalid("token", "the token is not printable ASCII"))
            })
            .transpose()
            .map(Bearer)
    }

    /// Adds the header to a request of any kind (a health check's, say).
    pub fn authorize<T>(&self, call: &mut tonic::Request<T>) {
        if let Some(v) = &self.0 {
            call.metadata_mut().insert("authorization", v.clone());
        }
    }
}

impl Interceptor for Bearer {
    fn call(
        &mut self,
        mut call: tonic::Request<()>,
    ) -> std::result::Result<tonic::Request<()>, tonic::Status> {
        self.authorize(&mut call);
        Ok(call)
    }
}

/// Makes channels and clients to plpp servers, all with the same
/// settings.
#[derive(Clone, Debug)]
pub struct Connector {
    ca_pem: Option<Vec<u8>>,
    bearer: Bearer,
    settings: ClientSettings,
}

impl Connector {
    /// Reads the CA file and checks the token.
    pub fn new(settings: ClientSettings) -> Result<Self> {
        let ca_pem = settings
            .tls_ca
            .as_ref()
            .map(|p| std::fs::read(p).map_err(|e| Error::io(p, e)))
            .transpose()?;
        Ok(Connector {
            ca_pem,
            bearer: Bearer::new(settings.token.as_deref())?,
            settings,
        })
    }

    /// A connector with the default settings: plain text or the system's
    /// CA certificates, no token.
    pub fn plain() -> Self {
        Connector {
            ca_pem: None,
            bearer: Bearer::default(),
            settings: ClientSettings::default(),
        }
    }

    pub fn settings(&self) -> &ClientSettings {
        &self.settings
    }

    /// Whether a CA file was given (else `https://` servers are checked
    /// against the system's CA certificates).
    pub fn has_ca(&self) -> bool {
        self.ca_pem.is_some()
    }

    pub fn bearer(&self) -> &Bearer {
        &self.bearer
    }

    /// The endpoint of `addr` (`host:port`, `http://host:port` or
    /// `https://host:port`), over TLS when it is `https://`.
    pub fn endpoint(&self, addr: &str) -> Result<Endpoint> {
        let uri = if addr.contains("://") {
            addr.to_string()
        } else {
            format!("http://{addr}")
        };
        let mut e = Endpoint::from_shared(uri)
            .map_err(|e| Error::invalid("server", format!("{addr:?}: {e}")))?;
        if let Some(t) = self.settings.connect_timeout {
            e = e.connect_timeout(t);
        }
        if let Some(t) = self.settings.timeout {
            e = e.timeout(t);
        }
        if !addr.starts_with("https://") {
            return Ok(e);
        }
        let tls = match &self.ca_pem {
            Some(ca) => ClientTlsConfig::new().ca_certificate(Certificate::from_pem(ca)),
            None => ClientTlsConfig::new().with_native_roots(),
        };
        e.tls_config(tls)
            .map_err(|e| Error::invalid("tls-ca", format!("{addr}: {e}")))
    }

    /// A channel to `addr`, connected now.
    pub async fn channel(&self, addr: &str) -> Result<Channel> {
        self.endpoint(addr)?.connect().await.map_err(|e| {
            let why = error_chain(&e.to_string(), std::error::Error::source(&e));
            Error::Unavailable(format!("cannot connect to {addr}: {why}"))
        })
    }

    /// A client on a channel connected now.
    pub async fn connect(&self, addr: &str) -> Result<Client> {
        Ok(self.client(self.channel(addr).await?))
    }

    /// A client whose channel connects on its first call (so a server
    /// that is down now fails that call, not this); needs a Tokio runtime
    /// entered.
    pub fn connect_lazy(&self, addr: &str) -> Result<Client> {
        Ok(self.client(self.endpoint(addr)?.connect_lazy()))
    }

    /// A client on `channel`, with the token and the message limits.
    pub fn client(&self, channel: Channel) -> Client {
        PlppClient::with_interceptor(channel, self.bearer.clone())
            .max_decoding_message_size(self.settings.max_message)
            .max_encoding_message_size(self.settings.max_message)
    }
}

/// `message` and the errors under it, each once (a transport error's
/// message alone says little: the TLS or connection error is its source).
pub fn error_chain(message: &str, source: Option<&(dyn std::error::Error + 'static)>) -> String {
    let mut out = message.to_string();
    let mut source = source;
    while let Some(e) = source {
        let text = e.to_string();
        if !out.contains(&text) {
            out.push_str(": ");
            out.push_str(&text);
        }
        source = e.source();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_with_and_without_a_scheme() {
        let c = Connector::plain();
        assert!(c.endpoint("127.0.0.1:50051").is_ok());
        assert!(c.endpoint("http://[::1]:50051").is_ok());
        assert!(c.endpoint("bad host:1").is_err());
    }

    #[test]
    fn the_token_file_is_read_as_the_server_reads_it() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("tokens");
        std::fs::write(
            &p,
            "# rotated today\n\n  first-token-0123456789  \nsecond-token-abcdefgh\n",
        )
        .unwrap();
        assert_eq!(read_token_file(&p).unwrap(), "first-token-0123456789");
        std::fs::write(&p, "# only a comment\n").unwrap();
        assert!(read_token_file(&p).is_err());
        let mut call = tonic::Request::new(());
        Bearer::new(Some("first-token-0123456789"))
            .unwrap()
            .authorize(&mut call);
        assert_eq!(
            call.metadata().get("authorization").unwrap(),
            "Bearer first-token-0123456789"
        );
        assert!(Bearer::new(Some("jeton-\u{e9}-0123456789")).is_err());
    }
}
