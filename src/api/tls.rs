//! Optional TLS for both listeners (rustls, ring provider): a certificate
//! chain and its private key in PEM, ALPN offering HTTP/2 (gRPC) and
//! HTTP/1.1, TLS 1.2 and 1.3. The files are read again when they change
//! (cert-manager renews a Kubernetes secret in place): new handshakes get
//! the new certificate without a restart, connections already open keep
//! theirs, and a new pair that does not load (bad PEM, a key that does not
//! fit the certificate, one file renewed before the other) is logged and
//! the pair in use stays.

use std::path::{Path, PathBuf};
use std::sync::{Arc, RwLock};
use std::time::Duration;

use tokio_rustls::rustls::crypto::CryptoProvider;
use tokio_rustls::rustls::pki_types::pem::PemObject;
use tokio_rustls::rustls::pki_types::{CertificateDer, PrivateKeyDer};
use tokio_rustls::rustls::server::{ClientHello, ResolvesServerCert};
use tokio_rustls::rustls::sign::CertifiedKey;
use tokio_rustls::rustls::{self, ServerConfig};
use tokio_rustls::TlsAcceptor;

use super::file_stamp::{poll, Messages, Seen};
use crate::error::{Error, Result};

/// The certificate and key files and the pair loaded from them last.
#[derive(Debug)]
pub struct CertFiles {
    cert: PathBuf,
    key: PathBuf,
    provider: Arc<CryptoProvider>,
    current: RwLock<Arc<CertifiedKey>>,
    /// Both files' stamps when last read.
    seen: Seen,
}

/// What the listeners need: the acceptor, and the files behind it.
#[derive(Clone)]
pub struct Tls {
    pub acceptor: TlsAcceptor,
    pub files: Arc<CertFiles>,
}

fn load(cert: &Path, key: &Path, provider: &CryptoProvider) -> Result<CertifiedKey> {
    let certs: Vec<CertificateDer<'static>> = CertificateDer::pem_file_iter(cert)
        .and_then(|it| it.collect::<std::result::Result<Vec<_>, _>>())
        .map_err(|e| {
            Error::invalid(cert.display().to_string(), format!("PEM certificates: {e}"))
        })?;
    if certs.is_empty() {
        return Err(Error::invalid(
            cert.display().to_string(),
            "no CERTIFICATE block",
        ));
    }
    let key_der = PrivateKeyDer::from_pem_file(key)
        .map_err(|e| Error::invalid(key.display().to_string(), format!("PEM private key: {e}")))?;
    CertifiedKey::from_der(certs, key_der, provider)
        .map_err(|e| Error::invalid("--tls-key", format!("does not fit the certificate: {e}")))
}

impl CertFiles {
    /// Reads both files again if either changed. `Ok(true)`: the new pair
    /// serves new handshakes; an error leaves the pair in use.
    pub fn reload(&self) -> Result<bool> {
        // A pair that fails is tried again when a file changes again (the
        // other half arriving, say).
        if !self.seen.changed(&[&self.cert, &self.key]) {
            return Ok(false);
        }
        let pair = load(&self.cert, &self.key, &self.provider)?;
        *self.current.write().unwrap_or_else(|p| p.into_inner()) = Arc::new(pair);
        Ok(true)
    }

    /// Polls the files every `every` while `self` lives.
    pub fn watch(self: &Arc<Self>, every: Duration) {
        poll(
            self,
            every,
            CertFiles::reload,
            Messages {
                reloaded: "TLS: certificate and key read again",
                kept: "TLS: certificate files not read again; the certificate in use stays",
            },
        );
    }
}

impl ResolvesServerCert for CertFiles {
    fn resolve(&self, _hello: ClientHello<'_>) -> Option<Arc<CertifiedKey>> {
        Some(
            self.current
                .read()
                .unwrap_or_else(|p| p.into_inner())
                .clone(),
        )
    }
}

/// The server side of TLS, made from PEM files (read again by
/// [`CertFiles::watch`]).
pub(crate) fn acceptor(cert: &Path, key: &Path) -> Result<Tls> {
    // ring, not aws-lc-rs: it builds with cc alone (no cmake) in CI and in
    // the container build. Its provider lacks post-quantum key exchange,
    // which rustls now flags as deprecated; classical ECDHE stays.
    #[allow(deprecated)]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let seen = Seen::of(&[cert, key]);
    let pair = load(cert, key, &provider)?;
    let files = Arc::new(CertFiles {
        cert: cert.to_path_buf(),
        key: key.to_path_buf(),
        provider: provider.clone(),
        current: RwLock::new(Arc::new(pair)),
        seen,
    });
    let mut config = ServerConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .map_err(|e| Error::Internal(format!("TLS versions: {e}")))?
        .with_no_client_auth()
        .with_cert_resolver(files.clone());
    config.alpn_protocols = vec![b"h2".to_vec(), b"http/1.1".to_vec()];
    Ok(Tls {
        acceptor: TlsAcceptor::from(Arc::new(config)),
        files,
    })
}
