//! Optional TLS for both listeners (rustls, ring provider): a certificate
//! chain and its private key in PEM, ALPN offering HTTP/2 (gRPC) and
//! HTTP/1.1, TLS 1.2 and 1.3.

use std::path::Path;
use std::sync::Arc;

use tokio_rustls::rustls::pki_types::pem::PemObject;
use tokio_rustls::rustls::pki_types::{CertificateDer, PrivateKeyDer};
use tokio_rustls::rustls::{self, ServerConfig};
use tokio_rustls::TlsAcceptor;

use crate::error::{Error, Result};

/// The server side of TLS, made from PEM files at start.
pub fn acceptor(cert: &Path, key: &Path) -> Result<TlsAcceptor> {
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
    let key = PrivateKeyDer::from_pem_file(key)
        .map_err(|e| Error::invalid(key.display().to_string(), format!("PEM private key: {e}")))?;
    // ring, not aws-lc-rs: it builds with cc alone (no cmake) in CI and in
    // the container build. Its provider lacks post-quantum key exchange,
    // which rustls now flags as deprecated; classical ECDHE stays.
    #[allow(deprecated)]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let mut config = ServerConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .map_err(|e| Error::Internal(format!("TLS versions: {e}")))?
        .with_no_client_auth()
        .with_single_cert(certs, key)
        .map_err(|e| Error::invalid("--tls-key", format!("does not fit the certificate: {e}")))?;
    config.alpn_protocols = vec![b"h2".to_vec(), b"http/1.1".to_vec()];
    Ok(TlsAcceptor::from(Arc::new(config)))
}
