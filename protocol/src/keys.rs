//! Key expressions. Every key lives under `envopt/<namespace>/…`:
//!
//! | key | kind | content |
//! |---|---|---|
//! | `envopt/<ns>/ctl` | queryable | hello, create, batched step over worlds, list |
//! | `envopt/<ns>/<world>/ctl` | queryable | reset, step, spec, state, close of one world |
//! | `envopt/<ns>/<world>/obs/<obstacle>` | put | one obstacle's local observation after each step (decentralized mode) |
//! | `envopt/<ns>/<world>/act/<obstacle>` | put | one obstacle's action, tagged with the step it answers |
//! | `envopt/<ns>/<world>/msg/<to>/<from>/<layer>` | put | worker `from`'s hidden state of round `layer` for worker `to` (K > 1; the daemon only routes it) |
//! | `envopt/<ns>/<world>/state` | put | full world state after each step |
//! | `envopt/<ns>/<world>/episode` | put | one summary per finished episode |
//! | `envopt/<ns>/<world>/events` | put | rejected actions, deadline defaults (decentralized mode) |
//! | `envopt/<ns>/daemon` | liveliness | the daemon is up |
//! | `envopt/<ns>/owner/<owner>/<session>` | liveliness | a client holding the lease of the worlds it created as `owner` |
//! | `envopt/<ns>/owner/<owner>/ctl` | queryable | what `envopt/<ns>/ctl` takes, as `owner`: its `create`s are `owner`'s (the key the ACL can bind to a certificate) |
//!
//! Ids are 1–64 characters of ASCII letters, digits, `-`, `_` and `.`; anything that zenoh
//! treats specially (`*`, `$`, `/`, `?`, `#`, whitespace) is refused.

use crate::error::KeyError;

pub const ROOT: &str = "envopt";
pub const MAX_ID_LEN: usize = 64;
/// World ids that would collide with a namespace-level key.
pub const RESERVED_WORLD_IDS: [&str; 3] = ["ctl", "daemon", "owner"];

fn validate(what: &'static str, id: &str) -> Result<(), KeyError> {
    if id.is_empty() {
        return Err(KeyError::Empty { what });
    }
    if id.chars().count() > MAX_ID_LEN {
        return Err(KeyError::TooLong { what, id: id.to_string(), max: MAX_ID_LEN });
    }
    if let Some(ch) = id.chars().find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))) {
        return Err(KeyError::BadChar { what, id: id.to_string(), ch });
    }
    Ok(())
}

/// A validated namespace id.
pub fn namespace(id: &str) -> Result<&str, KeyError> {
    validate("namespace", id).map(|_| id)
}

/// A validated world id (also refuses the reserved ids).
pub fn world(id: &str) -> Result<&str, KeyError> {
    validate("world", id)?;
    if RESERVED_WORLD_IDS.contains(&id) {
        return Err(KeyError::Reserved { what: "world", id: id.to_string() });
    }
    Ok(id)
}

pub fn namespace_ctl(ns: &str) -> String {
    format!("{ROOT}/{ns}/ctl")
}

pub fn world_ctl(ns: &str, world: &str) -> String {
    format!("{ROOT}/{ns}/{world}/ctl")
}

/// Matches every world's control key of a namespace.
pub fn all_world_ctl(ns: &str) -> String {
    format!("{ROOT}/{ns}/*/ctl")
}

pub fn observation(ns: &str, world: &str, obstacle: u32) -> String {
    format!("{ROOT}/{ns}/{world}/obs/{obstacle}")
}

pub fn action(ns: &str, world: &str, obstacle: u32) -> String {
    format!("{ROOT}/{ns}/{world}/act/{obstacle}")
}

/// Matches every obstacle's action key of every world of a namespace.
pub fn all_actions(ns: &str) -> String {
    format!("{ROOT}/{ns}/*/act/*")
}

/// Where obstacle `from`'s worker sends its hidden state of round `layer` to obstacle `to`'s
/// worker (K > 1), once per listener. Receiver first, so that a worker's inbox is one key
/// expression for the whole run ([`inbox`]); the sender stays in the key, where the ACL checks it.
pub fn message(ns: &str, world: &str, to: u32, from: u32, layer: u32) -> String {
    format!("{ROOT}/{ns}/{world}/msg/{to}/{from}/{layer}")
}

/// Every round message sent to obstacle `to`, from any sender, of any round: what its worker
/// subscribes to, once.
pub fn inbox(ns: &str, world: &str, to: u32) -> String {
    format!("{ROOT}/{ns}/{world}/msg/{to}/*/*")
}

pub fn state(ns: &str, world: &str) -> String {
    format!("{ROOT}/{ns}/{world}/state")
}

/// Matches every world's state key of a namespace.
pub fn all_states(ns: &str) -> String {
    format!("{ROOT}/{ns}/*/state")
}

pub fn episode(ns: &str, world: &str) -> String {
    format!("{ROOT}/{ns}/{world}/episode")
}

pub fn events(ns: &str, world: &str) -> String {
    format!("{ROOT}/{ns}/{world}/events")
}

pub fn daemon_token(ns: &str) -> String {
    format!("{ROOT}/{ns}/daemon")
}

/// The liveliness token a client session declares for the worlds it creates as `owner`.
pub fn owner_token(ns: &str, owner: &str, session: &str) -> String {
    format!("{ROOT}/{ns}/owner/{owner}/{session}")
}

/// Where `owner` sends its namespace requests: a `create` there belongs to `owner`, whatever
/// its body says, so that an ACL that lets a certificate query only its own owner's key binds
/// the owner to the certificate (`envopt serve --bind-owners`).
pub fn owner_ctl(ns: &str, owner: &str) -> String {
    format!("{ROOT}/{ns}/owner/{owner}/ctl")
}

/// Every owner's control key of a namespace.
pub fn all_owner_ctl(ns: &str) -> String {
    format!("{ROOT}/{ns}/owner/*/ctl")
}

/// The owner of an owner control key of namespace `ns`.
pub fn parse_owner_ctl<'a>(ns: &str, key: &'a str) -> Option<&'a str> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?.strip_prefix(ns)?.strip_prefix("/owner/")?;
    let owner = rest.strip_suffix("/ctl")?;
    validate("owner", owner).is_ok().then_some(owner)
}

/// Every owner token of a namespace.
pub fn all_owner_tokens(ns: &str) -> String {
    format!("{ROOT}/{ns}/owner/*/*")
}

/// `(owner, session)` of an owner token of namespace `ns`.
pub fn parse_owner_token<'a>(ns: &str, key: &'a str) -> Option<(&'a str, &'a str)> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?.strip_prefix(ns)?.strip_prefix("/owner/")?;
    let (owner, session) = rest.split_once('/')?;
    (validate("owner", owner).is_ok() && !session.is_empty() && !session.contains('/')).then_some((owner, session))
}

/// A validated owner id (the lease holder named in `create`).
pub fn owner(id: &str) -> Result<&str, KeyError> {
    validate("owner", id).map(|_| id)
}

/// Splits `envopt/<ns>/<world>/<rest…>` into its parts (`None` for another shape).
pub fn parse(key: &str) -> Option<(&str, &str, Vec<&str>)> {
    let mut parts = key.split('/');
    if parts.next()? != ROOT {
        return None;
    }
    let ns = parts.next()?;
    let world = parts.next()?;
    Some((ns, world, parts.collect()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_wildcards_and_reserved_characters() {
        for bad in ["", "a*", "a/b", "$x", "q?", "h#", "a b", "**", "ü"] {
            assert!(namespace(bad).is_err(), "{bad:?} accepted");
            assert!(world(bad).is_err(), "{bad:?} accepted");
        }
        assert!(world("ctl").is_err());
        assert!(namespace(&"x".repeat(65)).is_err());
        assert_eq!(world("w-1_a.b"), Ok("w-1_a.b"));
    }

    #[test]
    fn builds_and_parses_keys() {
        assert_eq!(observation("ns", "w", 3), "envopt/ns/w/obs/3");
        assert_eq!(message("ns", "w", 3, 5, 1), "envopt/ns/w/msg/3/5/1");
        assert_eq!(inbox("ns", "w", 3), "envopt/ns/w/msg/3/*/*");
        assert_eq!(parse("envopt/ns/w/act/7"), Some(("ns", "w", vec!["act", "7"])));
        assert_eq!(parse("other/ns/w"), None);
    }
}
