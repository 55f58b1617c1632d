//! Connection caps checked before a websocket upgrade: in total, per client
//! address and per token. The fd limit alone would let one host (or one leaked
//! token) take every socket the relay has.

use std::collections::HashMap;
use std::net::IpAddr;
use std::sync::{Arc, Mutex};
use thiserror::Error;

/// Why a connection was refused before its upgrade.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum Refusal {
    /// The relay holds its maximum number of connections.
    #[error("relay full: {0} connections")]
    Total(usize),
    /// This address holds its maximum number of connections.
    #[error("too many connections from this address (limit {0})")]
    Addr(usize),
    /// This token holds its maximum number of connections.
    #[error("too many connections with this token (limit {0})")]
    Token(usize),
}

#[derive(Default)]
struct Tally {
    total: usize,
    by_addr: HashMap<IpAddr, usize>,
    by_token: HashMap<String, usize>,
}

/// The live connection counts, shared by every upgrade.
#[derive(Default)]
pub struct Admission {
    tally: Arc<Mutex<Tally>>,
}

/// The caps in force ([`crate::Limits`]).
#[derive(Debug, Clone, Copy)]
pub struct Caps {
    /// Connections in total.
    pub total: usize,
    /// Connections per client IP address.
    pub per_addr: usize,
    /// Connections per token.
    pub per_token: usize,
}

/// One admitted connection's place; dropping it frees the place.
pub struct Permit {
    tally: Arc<Mutex<Tally>>,
    addr: IpAddr,
    token: Option<String>,
}

fn lock(t: &Mutex<Tally>) -> std::sync::MutexGuard<'_, Tally> {
    t.lock().unwrap_or_else(|e| e.into_inner())
}

impl Admission {
    /// Takes a place for a connection from `addr` with `token`, or says which cap is full.
    pub fn admit(&self, caps: Caps, addr: IpAddr, token: Option<&str>) -> Result<Permit, Refusal> {
        let mut t = lock(&self.tally);
        if t.total >= caps.total {
            return Err(Refusal::Total(caps.total));
        }
        if t.by_addr.get(&addr).copied().unwrap_or(0) >= caps.per_addr {
            return Err(Refusal::Addr(caps.per_addr));
        }
        if let Some(tok) = token
            && t.by_token.get(tok).copied().unwrap_or(0) >= caps.per_token
        {
            return Err(Refusal::Token(caps.per_token));
        }
        t.total += 1;
        *t.by_addr.entry(addr).or_default() += 1;
        if let Some(tok) = token {
            *t.by_token.entry(tok.to_string()).or_default() += 1;
        }
        Ok(Permit { tally: self.tally.clone(), addr, token: token.map(str::to_string) })
    }

    /// Connections holding a place now.
    pub fn total(&self) -> usize {
        lock(&self.tally).total
    }
}

/// Decrements `key`'s count, forgetting keys that reach zero so the maps stay
/// as small as the set of live clients.
fn release<K: std::hash::Hash + Eq>(map: &mut HashMap<K, usize>, key: &K) {
    if let Some(n) = map.get_mut(key) {
        *n -= 1;
        if *n == 0 {
            map.remove(key);
        }
    }
}

impl Drop for Permit {
    fn drop(&mut self) {
        let mut t = lock(&self.tally);
        t.total -= 1;
        release(&mut t.by_addr, &self.addr);
        if let Some(tok) = &self.token {
            release(&mut t.by_token, tok);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn caps_hold_and_places_come_back() {
        let a = Admission::default();
        let caps = Caps { total: 3, per_addr: 2, per_token: 1 };
        let x: IpAddr = "10.0.0.1".parse().unwrap();
        let y: IpAddr = "10.0.0.2".parse().unwrap();
        let p1 = a.admit(caps, x, Some("t")).unwrap();
        assert_eq!(a.admit(caps, y, Some("t")).err(), Some(Refusal::Token(1)));
        let p2 = a.admit(caps, x, None).unwrap();
        assert_eq!(a.admit(caps, x, None).err(), Some(Refusal::Addr(2)));
        let p3 = a.admit(caps, y, None).unwrap();
        assert_eq!(a.admit(caps, y, None).err(), Some(Refusal::Total(3)));
        drop((p1, p2, p3));
        assert_eq!(a.total(), 0);
        assert!(lock(&a.tally).by_addr.is_empty() && lock(&a.tally).by_token.is_empty());
        assert!(a.admit(caps, y, Some("t")).is_ok());
    }
}
