#!/usr/bin/env bash
# Runs the daemon examples against a daemon of their own on a free loopback port, with
# timeouts everywhere; the daemon is stopped with SIGTERM and must exit 0.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=target/release/envopt
EX=target/release/examples
PORT=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
EP="tcp/127.0.0.1:$PORT"
"$BIN" serve --listen "$EP" &
DAEMON=$!
trap 'kill -9 $DAEMON 2>/dev/null || true' EXIT
timeout 60 "$EX/z_watch" --endpoint "$EP" --count 20 --seconds 40 &
WATCH=$!
sleep 1
timeout 60 "$EX/z_step" --endpoint "$EP" --steps 600
wait $WATCH
kill -TERM $DAEMON
timeout 5 tail --pid=$DAEMON -f /dev/null
wait $DAEMON
echo "daemon examples: ok"
