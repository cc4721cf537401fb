//! Shared helpers of the daemon tests: a daemon on a free loopback port, client sessions, and
//! requests with deadlines (nothing here waits without a timeout).
#![allow(dead_code)]

use std::time::Duration;

use envopt::service::{serve, ServeConfig, ServeReport};
use envopt_protocol::{Body, Frame};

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

/// A client session connected to `endpoint` (see [`envopt::client::open`]).
pub async fn client(endpoint: &str) -> zenoh::Session {
    envopt::client::open(endpoint, TIMEOUT).await.unwrap_or_else(|e| panic!("{e}"))
}

/// Waits until the daemon's liveliness token for `ns` is visible.
pub async fn wait_for_daemon(session: &zenoh::Session, ns: &str) {
    envopt::client::wait_for_daemon(session, ns, TIMEOUT).await.expect("daemon did not come up");
}

/// Sends raw bytes as a query and returns the single reply's bytes.
pub async fn request_raw(session: &zenoh::Session, key: &str, payload: Vec<u8>) -> Vec<u8> {
    envopt::client::query(session, key, payload, TIMEOUT).await.unwrap_or_else(|e| panic!("{e}"))
}

/// The reply frame of a request, error replies included.
pub async fn request(session: &zenoh::Session, key: &str, frame: &Frame) -> Frame {
    envopt::client::call(session, key, frame, TIMEOUT).await.unwrap_or_else(|e| panic!("{e}"))
}

/// The error code and message of an error reply (panics on anything else).
pub fn expect_error(frame: &Frame) -> (envopt_protocol::ErrorCode, String) {
    match &frame.header.body {
        Body::Error { code, message } => (*code, message.clone()),
        other => panic!("expected an error, got {other:?}"),
    }
}
