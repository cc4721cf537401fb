//! What the daemon examples share: connection arguments and a session that waits for the
//! daemon (a client-mode session cannot open while nothing listens yet).

use std::time::Duration;

use clap::Args;

pub type Error = Box<dyn std::error::Error + Send + Sync>;

#[derive(Args, Debug, Clone)]
pub struct CommonArgs {
    /// The daemon's endpoint.
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub endpoint: String,
    #[arg(long, default_value = "default")]
    pub namespace: String,
    /// How long to wait for the daemon to come up.
    #[arg(long, default_value_t = 10)]
    pub wait_secs: u64,
}

impl CommonArgs {
    pub fn config(&self) -> Result<zenoh::Config, Error> {
        let mut config = zenoh::Config::default();
        config.insert_json5("mode", "\"client\"")?;
        config.insert_json5("connect/endpoints", &serde_json::to_string(&[&self.endpoint])?)?;
        config.insert_json5("scouting/multicast/enabled", "false")?;
        Ok(config)
    }

    /// Opens a session, retrying until the daemon listens or `wait_secs` have passed.
    pub async fn open(&self) -> Result<zenoh::Session, Error> {
        let deadline = tokio::time::Instant::now() + Duration::from_secs(self.wait_secs);
        loop {
            match zenoh::open(self.config()?).await {
                Ok(s) => return Ok(s),
                Err(e) if tokio::time::Instant::now() >= deadline => {
                    return Err(format!("no daemon at {}: {e}", self.endpoint).into())
                }
                Err(_) => tokio::time::sleep(Duration::from_millis(100)).await,
            }
        }
    }
}
