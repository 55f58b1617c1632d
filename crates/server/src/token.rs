//! Signed room tokens: who may publish or view in which room, until when.
//!
//! A token is `v1.<claims>.<mac>`, both parts base64url without padding; the
//! claims are JSON `{"room":R,"role":"publish"|"view","exp":UNIX_SECONDS}` and the
//! MAC is HMAC-SHA256 over the claims part with `SALAM_SECRET`. Self-contained
//! so the relay needs no user database, and short enough for a URL query.

use base64::Engine;
use base64::engine::general_purpose::URL_SAFE_NO_PAD;
use hmac::{Hmac, Mac};
use serde::{Deserialize, Serialize};
use sha2::Sha256;
use thiserror::Error;

type HmacSha256 = Hmac<Sha256>;

/// The longest token lifetime a relay accepts and `salam token` mints unless
/// `SALAM_MAX_TOKEN_LIFETIME` says otherwise: a day.
pub const DEFAULT_MAX_LIFETIME_S: u64 = 24 * 3600;

/// Clock skew between the minting machine and the relay that a fresh
/// maximum-lifetime token may show.
const SKEW_S: u64 = 60;

/// Roles are part of the wire vocabulary; re-exported so token users need one import.
pub use relay_proto::Role;

/// The signed statement inside a token.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Claims {
    /// Room the token is good for.
    pub room: String,
    /// What the holder may do there.
    pub role: Role,
    /// Expiry, seconds since the Unix epoch.
    pub exp: u64,
}

/// Why a token was refused.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum TokenError {
    /// Not `v1.<claims>.<mac>`.
    #[error("token is not of the form v1.<claims>.<mac>")]
    Format,
    /// The MAC does not match: wrong secret or tampered claims.
    #[error("token signature does not match")]
    Signature,
    /// Claims are not the expected JSON.
    #[error("token claims are unreadable")]
    Claims,
    /// Past its expiry.
    #[error("token expired {0} s ago")]
    Expired(u64),
    /// Signed for another room.
    #[error("token is for room {0:?}")]
    WrongRoom(String),
    /// Expires further ahead than the relay's maximum lifetime.
    #[error("token lifetime exceeds the relay's maximum of {0} s")]
    TooLong(u64),
    /// An empty secret would make every token forgeable.
    #[error("the secret is empty")]
    EmptySecret,
}

fn mac_of(secret: &[u8], data: &[u8]) -> Result<HmacSha256, TokenError> {
    if secret.is_empty() {
        return Err(TokenError::EmptySecret);
    }
    let mut mac = HmacSha256::new_from_slice(secret).map_err(|_| TokenError::EmptySecret)?;
    mac.update(data);
    Ok(mac)
}

/// Signs `claims` with `secret`.
pub fn mint(secret: &[u8], claims: &Claims) -> Result<String, TokenError> {
    let json = serde_json::to_vec(claims).map_err(|_| TokenError::Claims)?;
    let body = URL_SAFE_NO_PAD.encode(json);
    let tag = mac_of(secret, body.as_bytes())?.finalize().into_bytes();
    Ok(format!("v1.{body}.{}", URL_SAFE_NO_PAD.encode(tag)))
}

/// Checks signature, expiry (against `now_s`, Unix seconds) and room; returns the claims.
pub fn verify(secret: &[u8], token: &str, room: &str, now_s: u64) -> Result<Claims, TokenError> {
    let mut parts = token.split('.');
    let (Some("v1"), Some(body), Some(tag), None) = (parts.next(), parts.next(), parts.next(), parts.next())
    else {
        return Err(TokenError::Format);
    };
    let tag = URL_SAFE_NO_PAD.decode(tag).map_err(|_| TokenError::Format)?;
    // verify_slice compares in constant time, so the MAC cannot be guessed bytewise.
    mac_of(secret, body.as_bytes())?.verify_slice(&tag).map_err(|_| TokenError::Signature)?;
    let json = URL_SAFE_NO_PAD.decode(body).map_err(|_| TokenError::Format)?;
    let claims: Claims = serde_json::from_slice(&json).map_err(|_| TokenError::Claims)?;
    if claims.exp <= now_s {
        return Err(TokenError::Expired(now_s - claims.exp));
    }
    if claims.room != room {
        return Err(TokenError::WrongRoom(claims.room));
    }
    Ok(claims)
}

/// Compares two secrets in constant time (for the admin token), so a
/// byte-by-byte guess learns nothing from response timing.
pub fn same(a: &[u8], b: &[u8]) -> bool {
    // Comparing MACs of both under one key keeps lengths from leaking too.
    let tag = |x: &[u8]| {
        let mut m = HmacSha256::new_from_slice(b"salam-compare").expect("HMAC takes any key length");
        m.update(x);
        m.finalize().into_bytes()
    };
    tag(a).iter().zip(tag(b).iter()).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

impl Claims {
    /// Refuses claims that expire more than `max_s` seconds after `now_s`.
    pub fn check_lifetime(&self, now_s: u64, max_s: u64) -> Result<(), TokenError> {
        if self.exp > now_s.saturating_add(max_s).saturating_add(SKEW_S) {
            return Err(TokenError::TooLong(max_s));
        }
        Ok(())
    }
}

/// Seconds since the Unix epoch, 0 if the clock is before it.
pub fn unix_now() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn claims(exp: u64) -> Claims {
        Claims { room: "r1".into(), role: Role::Publish, exp }
    }

    #[test]
    fn round_trip_and_refusals() {
        let t = mint(b"s3cret", &claims(1000)).unwrap();
        assert_eq!(verify(b"s3cret", &t, "r1", 999).unwrap(), claims(1000));
        assert_eq!(verify(b"other", &t, "r1", 999), Err(TokenError::Signature));
        assert_eq!(verify(b"s3cret", &t, "r1", 1005), Err(TokenError::Expired(5)));
        assert_eq!(verify(b"s3cret", &t, "r2", 999), Err(TokenError::WrongRoom("r1".into())));
        assert_eq!(verify(b"s3cret", "garbage", "r1", 0), Err(TokenError::Format));
        assert_eq!(mint(b"", &claims(1)), Err(TokenError::EmptySecret));
    }

    #[test]
    fn lifetime_is_bounded() {
        assert_eq!(claims(1000 + 3600).check_lifetime(1000, 3600), Ok(()));
        assert_eq!(claims(1000 + 3600 + SKEW_S).check_lifetime(1000, 3600), Ok(()));
        assert_eq!(claims(1000 + 7200).check_lifetime(1000, 3600), Err(TokenError::TooLong(3600)));
        assert_eq!(claims(u64::MAX).check_lifetime(u64::MAX, 1), Ok(()));
    }

    #[test]
    fn tampered_claims_are_refused() {
        let t = mint(b"k", &Claims { role: Role::View, ..claims(1000) }).unwrap();
        let body = URL_SAFE_NO_PAD.encode(serde_json::to_vec(&claims(1000)).unwrap());
        let mut parts: Vec<&str> = t.split('.').collect();
        parts[1] = &body;
        assert_eq!(verify(b"k", &parts.join("."), "r1", 0), Err(TokenError::Signature));
    }
}
