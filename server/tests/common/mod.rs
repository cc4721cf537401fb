//! Shared helpers of the daemon tests: a daemon on a free loopback port, client sessions, and
//! requests with deadlines (nothing here waits without a timeout).
#![allow(dead_code)]

use std::time::Duration;

use envopt::service::{serve, ServeConfig, ServeReport};
use envopt_protocol::{decode, encode, keys, Body, Frame};
use zenoh::qos::CongestionControl;

pub const TIMEOUT: Duration = Duration::from_secs(5);

/// A port that was free a moment ago.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

pub struct Daemon {
    pub endpoint: String,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<Result<ServeReport, envopt::service::ServeError>>>,
}

impl Daemon {
    /// Starts a daemon serving `namespaces` on a free port.
    pub async fn start(mut config: ServeConfig) -> Daemon {
        let endpoint = format!("tcp/127.0.0.1:{}", free_port());
        config.listen = vec![endpoint.clone()];
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(serve(config, async move {
            let _ = stopped.await;
        }));
        Daemon { endpoint, stop: Some(stop), task: Some(task) }
    }

    pub async fn stop(mut self) -> ServeReport {
        let _ = self.stop.take().unwrap().send(());
        tokio::time::timeout(TIMEOUT, self.task.take().unwrap()).await.expect("daemon stops in time").unwrap().unwrap()
    }
}

/// A client session connected to `endpoint` (multicast off, as the daemon). A client-mode
/// session fails to open while nothing listens yet, so retry until the deadline.
pub async fn client(endpoint: &str) -> zenoh::Session {
    let deadline = tokio::time::Instant::now() + TIMEOUT;
    loop {
        let mut c = zenoh::Config::default();
        c.insert_json5("mode", "\"client\"").unwrap();
        c.insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]")).unwrap();
        c.insert_json5("scouting/multicast/enabled", "false").unwrap();
        match tokio::time::timeout(TIMEOUT, zenoh::open(c)).await.expect("session opens in time") {
            Ok(s) => return s,
            Err(e) if tokio::time::Instant::now() < deadline => {
                let _ = e;
                tokio::time::sleep(std::time::Duration::from_millis(50)).await;
            }
            Err(e) => panic!("cannot connect to {endpoint}: {e}"),
        }
    }
}

/// Waits until the daemon's liveliness token for `ns` is visible.
pub async fn wait_for_daemon(session: &zenoh::Session, ns: &str) {
    let deadline = tokio::time::Instant::now() + TIMEOUT;
    loop {
        let replies =
            session.liveliness().get(keys::daemon_token(ns)).timeout(Duration::from_millis(500)).await.unwrap();
        if let Ok(Ok(_)) = tokio::time::timeout(Duration::from_millis(600), replies.recv_async()).await {
            return;
        }
        assert!(tokio::time::Instant::now() < deadline, "daemon did not come up");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Sends raw bytes as a query and returns the single reply's bytes.
pub async fn request_raw(session: &zenoh::Session, key: &str, payload: Vec<u8>) -> Vec<u8> {
    let replies =
        session.get(key).payload(payload).congestion_control(CongestionControl::Block).timeout(TIMEOUT).await.unwrap();
    let reply = tokio::time::timeout(TIMEOUT, replies.recv_async()).await.expect("a reply in time").expect("a reply");
    let sample = reply.into_result().expect("an ok reply");
    // Exactly one reply per request.
    let extra = tokio::time::timeout(TIMEOUT, replies.recv_async()).await.expect("query completes in time");
    assert!(extra.is_err(), "more than one reply");
    sample.payload().to_bytes().into_owned()
}

pub async fn request(session: &zenoh::Session, key: &str, frame: &Frame) -> Frame {
    decode(&request_raw(session, key, encode(frame)).await).expect("reply decodes")
}

/// The error code and message of an error reply (panics on anything else).
pub fn expect_error(frame: &Frame) -> (envopt_protocol::ErrorCode, String) {
    match &frame.header.body {
        Body::Error { code, message } => (*code, message.clone()),
        other => panic!("expected an error, got {other:?}"),
    }
}
