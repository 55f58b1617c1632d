//! rustls for `wss://`: the roots a client trusts. The relay's server side
//! lives in `server::tls`; clients need only this half.

use relay_proto::tls::{certs, provider};
use std::path::Path;
use std::sync::Arc;

pub use relay_proto::tls::TlsError;

/// A client TLS configuration trusting `ca` (a PEM file, e.g. a self-signed
/// relay's certificate) or, without it, the system's root store.
pub fn client_config(ca: Option<&Path>) -> Result<Arc<rustls::ClientConfig>, TlsError> {
    let mut roots = rustls::RootCertStore::empty();
    match ca {
        Some(path) => {
            for c in certs(path)? {
                roots.add(c)?;
            }
        }
        None => {
            let found = rustls_native_certs::load_native_certs();
            for c in found.certs {
                // A broken system root must not stop the others from working.
                let _ = roots.add(c);
            }
            if roots.is_empty() {
                return Err(TlsError::Pem {
                    path: "system root store".into(),
                    msg: "no usable root certificate (give the relay's CA with --ca FILE)".into(),
                });
            }
        }
    }
    let config = rustls::ClientConfig::builder_with_provider(provider())
        .with_safe_default_protocol_versions()?
        .with_root_certificates(roots)
        .with_no_client_auth();
    Ok(Arc::new(config))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_or_empty_ca_is_a_one_line_error() {
        let e = client_config(Some(Path::new("/nonexistent.pem"))).unwrap_err().to_string();
        assert!(e.contains("/nonexistent.pem") && !e.contains('\n'), "{e}");
        let empty = std::env::temp_dir().join(format!("salam-empty-ca-{}.pem", std::process::id()));
        std::fs::write(&empty, "not a certificate\n").unwrap();
        let e = client_config(Some(&empty)).unwrap_err().to_string();
        let _ = std::fs::remove_file(&empty);
        assert!(e.contains("no CERTIFICATE"), "{e}");
    }
}
