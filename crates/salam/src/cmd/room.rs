//! The relay-and-room arguments shared by `salam send` and `salam view`, so
//! both spell and document them the same way.

use client::Target;
use server::token::Role;

/// Where to connect and as whom.
#[derive(clap::Args)]
pub struct RoomArgs {
    /// Relay address, ws://HOST:PORT or wss://HOST:PORT (TLS).
    #[arg(long)]
    pub server: String,
    /// For wss://: PEM file of the CA (or self-signed certificate) the relay's
    /// certificate must chain to; default: the system's root store.
    #[arg(long, value_name = "FILE")]
    pub ca: Option<std::path::PathBuf>,
    /// Room to join: 1-64 of A-Z a-z 0-9 . _ - (not `.` or `..`, which a
    /// page URL cannot hold).
    #[arg(long, value_parser = parse_room)]
    pub room: String,
    /// Room token (from `salam token`), if the relay has a secret.
    #[arg(long)]
    pub token: Option<String>,
    /// Display name shown to the other participants.
    #[arg(long)]
    pub name: Option<String>,
}

/// Checks a room name the way the relay's routes do, so a name the page
/// could never open is refused here, at once, with the rule.
pub fn parse_room(name: &str) -> Result<String, String> {
    if server::app::valid_room(name) {
        Ok(name.to_string())
    } else {
        Err(format!("{name:?}: {}", server::app::ROOM_RULE))
    }
}

impl RoomArgs {
    /// The client target for this room in `role`.
    pub fn target(&self, role: Role) -> Target {
        Target {
            server: self.server.clone(),
            room: self.room.clone(),
            token: self.token.clone(),
            role: Some(role),
            name: self.name.clone(),
            ca: self.ca.clone(),
        }
    }
}
