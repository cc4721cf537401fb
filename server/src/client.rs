//! A small client of the daemon over zenoh, shared by the tests, benches and examples: open a
//! session that waits for the daemon, wait for a namespace's token, and send requests that get
//! exactly one reply, each wait bounded by a deadline.
//!
//! The functions take a `zenoh::Session`, so callers keep full use of it (subscribers, puts).

use std::time::Duration;

use envopt_protocol::{decode, encode, keys, Body, DecodeError, ErrorCode, Frame};
use zenoh::qos::CongestionControl;

/// Why a request did not give a result.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error("no envopt daemon at {endpoint} within {waited:?}: {reason}")]
    Unavailable { endpoint: String, waited: Duration, reason: String },
    #[error("no reply from {key} within {timeout:?}")]
    Timeout { key: String, timeout: Duration },
    #[error("{key}: the query completed without a reply (nothing serves it, or the daemon went away)")]
    NoReply { key: String },
    #[error("{key}: more than one reply")]
    ExtraReply { key: String },
    #[error("undecodable reply: {0}")]
    Decode(#[from] DecodeError),
    #[error("the daemon refused the request ({code:?}): {message}")]
    Daemon { code: ErrorCode, message: String },
    #[error("zenoh: {0}")]
    Zenoh(String),
}

fn zerr(e: impl std::fmt::Display) -> ClientError {
    ClientError::Zenoh(e.to_string())
}

/// A client-mode configuration connecting to `endpoint`, multicast scouting off (as the daemon).
pub fn config(endpoint: &str) -> Result<zenoh::Config, ClientError> {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"client\"").map_err(zerr)?;
    let endpoints = serde_json::to_string(&[endpoint]).map_err(zerr)?;
    c.insert_json5("connect/endpoints", &endpoints).map_err(zerr)?;
    c.insert_json5("scouting/multicast/enabled", "false").map_err(zerr)?;
    Ok(c)
}

/// Opens a session to `endpoint`. A client-mode session cannot open while nothing listens yet,
/// so this retries until `wait` has passed.
pub async fn open(endpoint: &str, wait: Duration) -> Result<zenoh::Session, ClientError> {
    let deadline = tokio::time::Instant::now() + wait;
    loop {
        let attempt = tokio::time::timeout(wait.max(Duration::from_secs(1)), zenoh::open(config(endpoint)?)).await;
        match attempt {
            Ok(Ok(s)) => return Ok(s),
            Ok(Err(e)) if tokio::time::Instant::now() >= deadline => {
                return Err(ClientError::Unavailable { endpoint: endpoint.into(), waited: wait, reason: e.to_string() })
            }
            Err(_) => {
                return Err(ClientError::Unavailable {
                    endpoint: endpoint.into(),
                    waited: wait,
                    reason: "opening the session timed out".into(),
                })
            }
            Ok(Err(_)) => tokio::time::sleep(Duration::from_millis(50)).await,
        }
    }
}

/// Waits until the daemon's liveliness token for namespace `ns` is visible, at most `wait`.
pub async fn wait_for_daemon(session: &zenoh::Session, ns: &str, wait: Duration) -> Result<(), ClientError> {
    let deadline = tokio::time::Instant::now() + wait;
    loop {
        let replies =
            session.liveliness().get(keys::daemon_token(ns)).timeout(Duration::from_millis(500)).await.map_err(zerr)?;
        if let Ok(Ok(_)) = tokio::time::timeout(Duration::from_millis(600), replies.recv_async()).await {
            return Ok(());
        }
        if tokio::time::Instant::now() >= deadline {
            return Err(ClientError::Unavailable {
                endpoint: format!("namespace {ns:?}"),
                waited: wait,
                reason: "no liveliness token".into(),
            });
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Sends `payload` as a query (congestion control Block, as every request should) and returns
/// the bytes of its single reply.
pub async fn query(
    session: &zenoh::Session,
    key: &str,
    payload: Vec<u8>,
    timeout: Duration,
) -> Result<Vec<u8>, ClientError> {
    let replies = session
        .get(key)
        .payload(payload)
        .congestion_control(CongestionControl::Block)
        .timeout(timeout)
        .await
        .map_err(zerr)?;
    let timed_out = || ClientError::Timeout { key: key.into(), timeout };
    let grace = timeout + Duration::from_millis(500);
    let reply = tokio::time::timeout(grace, replies.recv_async())
        .await
        .map_err(|_| timed_out())?
        .map_err(|_| ClientError::NoReply { key: key.into() })?;
    let sample = reply.into_result().map_err(|e| match e.payload().try_to_string() {
        Ok(s) if s.contains("Timeout") => timed_out(),
        Ok(s) => ClientError::Zenoh(s.into_owned()),
        Err(_) => ClientError::Zenoh("an error reply".into()),
    })?;
    // Exactly one reply per request: the query then completes.
    match tokio::time::timeout(grace, replies.recv_async()).await {
        Ok(Err(_)) => {}
        Ok(Ok(_)) => return Err(ClientError::ExtraReply { key: key.into() }),
        Err(_) => return Err(timed_out()),
    }
    Ok(sample.payload().to_bytes().into_owned())
}

/// Sends a request and returns the reply frame, whatever it is (error replies included).
pub async fn call(session: &zenoh::Session, key: &str, frame: &Frame, timeout: Duration) -> Result<Frame, ClientError> {
    Ok(decode(&query(session, key, encode(frame), timeout).await?)?)
}

/// Sends a request and returns its result; an error reply becomes [`ClientError::Daemon`].
pub async fn request(
    session: &zenoh::Session,
    key: &str,
    frame: &Frame,
    timeout: Duration,
) -> Result<Frame, ClientError> {
    let reply = call(session, key, frame, timeout).await?;
    match reply.header.body {
        Body::Error { code, message } => Err(ClientError::Daemon { code, message }),
        _ => Ok(reply),
    }
}
