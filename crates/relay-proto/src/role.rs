//! A connection's role, as named in tokens, URLs and control messages.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// What a connection may do in its room.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// May publish one stream and view the others (a call participant).
    Publish,
    /// May only view.
    View,
}

/// A role name that is neither `publish` nor `view`.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("unknown role {0:?} (expected publish or view)")]
pub struct UnknownRole(pub String);

impl Role {
    /// The lower-case name used in tokens, URLs and control messages.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Publish => "publish",
            Role::View => "view",
        }
    }
}

impl std::str::FromStr for Role {
    type Err = UnknownRole;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "publish" => Ok(Role::Publish),
            "view" => Ok(Role::View),
            other => Err(UnknownRole(other.to_string())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for r in [Role::Publish, Role::View] {
            assert_eq!(r.as_str().parse::<Role>(), Ok(r));
        }
        let e = "admin".parse::<Role>().unwrap_err().to_string();
        assert_eq!(e, r#"unknown role "admin" (expected publish or view)"#);
    }
}
