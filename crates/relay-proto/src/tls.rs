//! The TLS pieces both ends of a `wss://` link share (feature `tls`): the
//! crypto provider, reading PEM certificates, and the error that names the
//! file. The relay's acceptor is `server::tls`, the client's roots
//! `client::tls`; this is what they had in two copies.

use rustls_pki_types::CertificateDer;
use rustls_pki_types::pem::PemObject;
use std::path::Path;
use std::sync::Arc;
use thiserror::Error;

/// Why a TLS configuration could not be built.
#[derive(Debug, Error)]
pub enum TlsError {
    /// A PEM file is missing or holds nothing usable.
    #[error("{path}: {msg}")]
    Pem {
        /// The file.
        path: String,
        /// What is wrong.
        msg: String,
    },
    /// rustls refused the certificate, key or roots.
    #[error("TLS: {0}")]
    Rustls(#[from] rustls::Error),
}

/// A [`TlsError::Pem`] naming `path`.
pub fn pem_err(path: &Path, msg: impl ToString) -> TlsError {
    TlsError::Pem { path: path.display().to_string(), msg: msg.to_string() }
}

/// ring, not aws-lc-rs: the NATS client already links ring, and aws-lc-rs
/// needs a C toolchain with cmake. rustls marks ring's provider deprecated
/// for lacking post-quantum key exchange, which a stream of face points can live without.
#[allow(deprecated)]
pub fn provider() -> Arc<rustls::crypto::CryptoProvider> {
    Arc::new(rustls::crypto::ring::default_provider())
}

/// Every certificate in a PEM file (a chain, or CA roots); none is an error.
pub fn certs(path: &Path) -> Result<Vec<CertificateDer<'static>>, TlsError> {
    let certs = CertificateDer::pem_file_iter(path)
        .map_err(|e| pem_err(path, e))?
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| pem_err(path, e))?;
    if certs.is_empty() {
        return Err(pem_err(path, "no CERTIFICATE in this PEM file"));
    }
    Ok(certs)
}
