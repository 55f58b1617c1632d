//! `salam token`: mints a signed room token from `SALAM_SECRET`.

use anyhow::Context;
use server::token::{Claims, Role, mint, unix_now};

/// Arguments of `salam token`.
#[derive(clap::Args)]
pub struct Args {
    /// Room the token is good for.
    #[arg(long)]
    room: String,
    /// What the holder may do: publish (publish and view) or view.
    #[arg(long, default_value = "publish")]
    role: String,
    /// Lifetime: a number with s, m, h or d (e.g. 90s, 30m, 1h, 7d).
    #[arg(long, default_value = "1h")]
    ttl: String,
}

/// Parses `90s`, `30m`, `1h`, `7d` (a bare number is seconds).
pub fn parse_ttl(s: &str) -> anyhow::Result<u64> {
    let s = s.trim();
    let (num, unit) = match s.char_indices().find(|(_, c)| !c.is_ascii_digit()) {
        Some((i, _)) => (&s[..i], &s[i..]),
        None => (s, "s"),
    };
    let n: u64 = num.parse().with_context(|| format!("--ttl {s:?}: expected e.g. 30m, 1h, 7d"))?;
    let mul = match unit {
        "s" => 1,
        "m" => 60,
        "h" => 3600,
        "d" => 86_400,
        _ => anyhow::bail!("--ttl {s:?}: unit must be s, m, h or d"),
    };
    n.checked_mul(mul).filter(|&t| t > 0).with_context(|| format!("--ttl {s:?}: must be positive and sane"))
}

/// The longest token lifetime: `SALAM_MAX_TOKEN_LIFETIME` (e.g. 12h) or a
/// day. `salam serve` refuses longer tokens and `salam token` mints none.
pub fn max_lifetime() -> anyhow::Result<u64> {
    match std::env::var("SALAM_MAX_TOKEN_LIFETIME") {
        Ok(s) if !s.is_empty() => parse_ttl(&s).context("SALAM_MAX_TOKEN_LIFETIME"),
        _ => Ok(server::token::DEFAULT_MAX_LIFETIME_S),
    }
}

/// Runs `salam token`: prints the token on stdout.
pub fn run(args: Args) -> anyhow::Result<()> {
    let secret = std::env::var("SALAM_SECRET").ok().filter(|s| !s.is_empty());
    let secret = secret.context("SALAM_SECRET is not set: it is the key tokens are signed with")?;
    anyhow::ensure!(server::app::valid_room(&args.room), "--room {:?}: 1-64 of [A-Za-z0-9._-]", args.room);
    let role: Role = args.role.parse()?;
    let ttl = parse_ttl(&args.ttl)?;
    let max = max_lifetime()?;
    anyhow::ensure!(
        ttl <= max,
        "--ttl {}: longer than the relays' maximum token lifetime of {max} s (SALAM_MAX_TOKEN_LIFETIME)",
        args.ttl
    );
    let exp = unix_now().saturating_add(ttl);
    println!("{}", mint(secret.as_bytes(), &Claims { room: args.room, role, exp })?);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::parse_ttl;

    #[test]
    fn ttl_units() {
        assert_eq!(parse_ttl("90").unwrap(), 90);
        assert_eq!(parse_ttl("30m").unwrap(), 1800);
        assert_eq!(parse_ttl("1h").unwrap(), 3600);
        assert_eq!(parse_ttl("7d").unwrap(), 604_800);
        assert!(parse_ttl("1y").is_err());
        assert!(parse_ttl("0s").is_err());
        assert!(parse_ttl("h").is_err());
    }
}
