"""Decentralized rollouts: one world in lockstep or realtime mode, one worker process per obstacle.

    python -m envopt.rollout --policy FILE --obstacles M --episodes E [--mode lockstep|realtime]
        [--deadline-ms D] [--period-ms P] [--endpoint EP | --spawn-daemon] [--seed S] [--out DIR]
    python -m envopt.rollout --sweep --policy FILE --obstacles M --episodes E --out DIR
        [--periods 10,20,50,100] [--drops 0.1,0.3,0.5] [--delays 10,30,100] [--base-period-ms 50]

The launcher creates the world, starts one :mod:`envopt.worker` per obstacle (``multiprocessing``
with the spawn start method: a fresh interpreter and its own zenoh session each), waits until
every worker's liveliness token is present, then drives the episodes: it resets the world with
seed ``S + k`` for episode ``k`` (the seeds ``envopt.evaluate`` gives its trials) and waits for
the episode's summary on ``…/episode``. Nothing else passes through the launcher: observations
go from the daemon to each worker and actions back, and the daemon steps the world when every
worker has answered (lockstep) or at its period (realtime).

It prints the table ``envopt.evaluate`` prints and writes the same ``results.json`` (method
``learned``), each episode's row carrying the steps at which the daemon had no action of an
obstacle's own (``defaulted`` and ``defaulted_by_obstacle``, from the episode summary: lockstep
deadline misses, realtime answers after the tick) and the actions it refused as stale
(``late``).

``--centralized`` runs the same policy file in this one process instead, stepping the world
through its control key with every obstacle's action from its own observation (the reference
the decentralized run is compared with).
"""

import argparse
import json
import multiprocessing
import os
import queue
import sys
import time
import uuid
from collections.abc import Sequence

import numpy as np
import zenoh

from . import protocol as P
from .client import DEFAULT_ENDPOINT, Client
from .errors import DaemonUnavailable, EnvOptError
from .results import episode_row, summarize, table
from .worker import ROUND_MS, run_in_process, worker_token

EVALUATE_SEED = 1_000_000  # envopt.evaluate's default seed of trial 0


def online_config(obstacles: int) -> str:
    """The world config of ``envopt.evaluate``'s online trials (rewards do not change the motion)."""
    return f"[online]\nobstacles = {int(obstacles)}\n"


def _episode_row(summary: dict, late: int = 0) -> dict:
    """An ``envopt.evaluate`` episode row, with the steps the daemon stepped an obstacle without
    an action of its own (``defaulted``: in all, and ``defaulted_by_obstacle``) and the actions
    it refused as stale (``late``)."""
    out = episode_row(summary)
    out["steps"] = int(summary["steps"])
    by_obstacle = [int(d) for d in summary.get("defaulted", [])]
    out["defaulted"], out["defaulted_by_obstacle"], out["late"] = sum(by_obstacle), by_obstacle, int(late)
    return out


def round_deadline_ms(layers: int, mode: str, deadline_ms: int | None, period_ms: int | None) -> float:
    """How long a worker waits for its neighbours in one communication round: the default
    (``worker.ROUND_MS``), but in realtime all K − 1 rounds within half a period, and in lockstep
    within half the step deadline (the daemon's defaults: 50 and 500 ms)."""
    budget = (period_ms or 50) if mode == "realtime" else (deadline_ms or 500)
    return min(float(ROUND_MS), budget / 2 / max(layers - 1, 1))


class Launcher:
    """A world of ``obstacles`` obstacles and one worker process per obstacle: spawned here, or,
    with ``spawn_workers=False``, started by the user anywhere that reaches the router (the
    launcher waits ``start_timeout`` for their liveliness tokens)."""

    def __init__(
        self,
        policy_path: str,
        obstacles: int,
        endpoint: str = DEFAULT_ENDPOINT,
        namespace: str = "default",
        mode: str = "lockstep",
        deadline_ms: int | None = None,
        period_ms: int | None = None,
        timeout: float = 10.0,
        start_timeout: float = 120.0,
        config: str = "",
        worker_options: dict | None = None,
        world: str | None = None,
        spawn_workers: bool = True,
        log=None,
    ) -> None:
        from .policy import PolicyFile
        from .worker import _check_id

        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"mode {mode!r}: lockstep or realtime")
        if obstacles < 1:
            raise ValueError(f"--obstacles must be positive, got {obstacles}")
        self.policy_path, self.policy = str(policy_path), PolicyFile.load(policy_path)
        self.obstacles, self.endpoint, self.namespace, self.mode = int(obstacles), endpoint, namespace, mode
        self.client = Client(endpoint, namespace, timeout=timeout)
        self.world = _check_id("world", world) if world is not None else f"ro-{uuid.uuid4().hex[:10]}"
        self.spawn_workers, self.log = bool(spawn_workers), log
        self.reports = None
        self.worker_options = dict(worker_options or {})
        if self.policy.layers > 1 and "round_ms" not in self.worker_options:
            self.worker_options["round_ms"] = round_deadline_ms(self.policy.layers, mode, deadline_ms, period_ms)
        self.workers: list = []
        self._events: queue.SimpleQueue = queue.SimpleQueue()
        try:
            self._create_args = (self.world, "online_continuous", online_config(obstacles) + config, mode, deadline_ms, period_ms)
            self.spec = self.client.create(*self._create_args)
            if int(self.spec["observation"]["width"]) != self.policy.width:
                raise ValueError(
                    f"the policy reads observations of width {self.policy.width}, the world sends {self.spec['observation']['width']} (another layout)"
                )
            s = self.client.session
            self._declared = [
                s.declare_subscriber(P.episode_key(namespace, self.world), lambda x: self._events.put(("episode", x.payload.to_bytes()))),
                s.declare_subscriber(f"envopt/{namespace}/{self.world}/events", lambda x: self._events.put(("event", x.payload.to_bytes()))),
                # With history: the daemon's token is there already, and only a subscriber that saw
                # it is told when it goes.
                s.liveliness().declare_subscriber(P.daemon_token(namespace), self._on_daemon, history=True),
            ]
            if self.spawn_workers:
                self._start_workers(start_timeout)
            else:
                self._await_workers(start_timeout)
        except BaseException:
            self.close()
            raise

    def _on_daemon(self, sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            self._events.put(("daemon_gone", b""))

    def _start_workers(self, timeout: float) -> None:
        # One BLAS thread per worker: M workers with a thread per core each would only compete.
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")
        self._ctx = multiprocessing.get_context("spawn")
        self.reports = self._ctx.Queue()
        self.workers = [self._spawn(j) for j in range(self.obstacles)]
        deadline = time.monotonic() + timeout
        while (present := self.present()) < self.obstacles:
            dead = [j for j, p in enumerate(self.workers) if p.exitcode is not None]
            if dead:
                raise RuntimeError(f"workers {dead} exited (status {[self.workers[j].exitcode for j in dead]}) before the rollout began")
            if time.monotonic() > deadline:
                raise TimeoutError(f"{present} of {self.obstacles} workers were up after {timeout} s")
            time.sleep(0.05)

    def worker_command(self, j: int) -> str:
        """The command line that starts obstacle ``j``'s worker on another machine."""
        extra = "".join(f" --{k.replace('_', '-')} {v}" for k, v in self.worker_options.items())
        return f"python -m envopt.worker --policy {self.policy_path} --world {self.world} --obstacle {j} --endpoint {self.endpoint} --namespace {self.namespace}{extra}"

    def _await_workers(self, timeout: float) -> None:
        if self.log is not None:
            print(f"envopt.rollout: world {self.world} is up; waiting {timeout:.0f} s for its {self.obstacles} workers:", file=self.log, flush=True)
            for j in range(self.obstacles):
                print(f"  {self.worker_command(j)}", file=self.log, flush=True)
        deadline = time.monotonic() + timeout
        while (present := self.present()) < self.obstacles:
            if time.monotonic() > deadline:
                raise TimeoutError(f"{present} of {self.obstacles} workers of world {self.world} were up after {timeout} s")
            time.sleep(0.1)

    def recover(self, timeout: float = 60.0) -> None:
        """After the daemon went away: waits for it (or its successor on the same endpoint) and
        creates the world again under the same name. The workers follow by themselves: zenoh
        reconnects their sessions and their subscriptions name the same keys."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.client._wait_for_daemon(max(deadline - time.monotonic(), 0.5))
                self.client.create(*self._create_args)
                break
            except EnvOptError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        while not self._events.empty():  # the old daemon's last words
            self._events.get_nowait()
        wait_until = time.monotonic() + timeout
        while self.present() < self.obstacles:
            if time.monotonic() > wait_until:
                raise TimeoutError(f"{self.present()} of {self.obstacles} workers came back within {timeout} s")
            time.sleep(0.05)

    def _spawn(self, j: int):
        p = self._ctx.Process(
            target=run_in_process, args=(self.policy_path, self.world, j, self.endpoint, self.namespace, self.reports, self.worker_options), daemon=True
        )
        p.start()
        return p

    def restart_worker(self, j: int) -> None:
        """Starts obstacle ``j``'s worker again (after it died or was killed)."""
        if not self.spawn_workers:
            raise RuntimeError("this launcher does not run the workers: restart it where it runs")
        old = self.workers[j]
        if old.is_alive():
            old.terminate()
        old.join(5.0)
        self.workers[j] = self._spawn(j)

    def present(self) -> int:
        """How many workers' liveliness tokens the router knows."""
        replies = self.client.session.liveliness().get(worker_token(self.namespace, self.world, "*"), timeout=1.0)
        return len({str(r.ok.key_expr) for r in replies if r.ok is not None})

    def episode(self, seed: int, timeout: float | None = None) -> dict:
        """Runs one episode from ``seed``; its row (metrics, defaulted and late decisions)."""
        _, episode = self.client.reset(self.world, seed)
        spec = self.spec
        if timeout is None:  # every step at its deadline, and then some
            per_step = max(float(spec.get("time_step", 0.1)), 0.5) + 0.5
            timeout = 30.0 + int(spec["max_steps"]) * per_step
        deadline = time.monotonic() + timeout
        late = 0
        while True:
            try:
                kind, payload = self._events.get(timeout=min(max(deadline - time.monotonic(), 0.0), 0.5))
            except queue.Empty:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"episode {episode} of {self.world} did not end within {timeout:.0f} s") from None
                continue
            if kind == "daemon_gone":
                raise DaemonUnavailable(f"the daemon at {self.endpoint} went away during episode {episode}")
            f = P.decode(payload)
            if f.episode != episode:
                continue  # a message of an earlier episode
            if kind == "event":
                # The event's fields sit in the body: {"kind": "event", "event": "rejected", "code": …}.
                if f.body.get("event") == "rejected" and f.body.get("code") == "stale_message":
                    late += 1
            elif kind == "episode":
                return _episode_row(f.body["summary"], late)

    def close(self) -> None:
        for p in self.workers:
            if p.is_alive():
                p.terminate()  # SIGTERM: the worker exits 0 within a second
        for p in self.workers:
            p.join(5.0)
            if p.is_alive():
                p.kill()
                p.join(5.0)
        self.workers = []
        c = getattr(self, "client", None)
        if c is not None:
            try:
                c.close_world(self.world, timeout=2.0)
            except EnvOptError:
                pass
            self._declared = []
            c.close()
            self.client = None


def centralized(policy, obstacles: int, seeds: Sequence[int], endpoint: str, namespace: str = "default", config: str = "") -> list[dict]:
    """The same policy in one process: every ``action_repeat`` steps the world's actions from its
    observation rows as the workers compute them (``PolicyFile.deployed_actions``), held in between."""
    client = Client(endpoint, namespace)
    world = f"rc-{uuid.uuid4().hex[:10]}"
    rows = []
    try:
        spec = client.create(world, "online_continuous", online_config(obstacles) + config)
        m = int(spec["obstacles"])
        for seed in seeds:
            obs, episode = client.reset(world, seed)
            step, actions = 0, np.zeros((m, 2), np.float32)
            while True:
                if step % policy.action_repeat == 0:
                    actions = policy.deployed_actions(obs)
                obs, _, outcome = client.step(world, episode, step, actions)
                step = outcome["step"]
                if outcome["terminated"] or outcome["truncated"]:
                    rows.append(_episode_row(outcome["info"]["episode"]))
                    break
        client.close_world(world)
    finally:
        client.close()
    return rows


def _numbers(flag: str, text: str, kind, low: float, high: float = float("inf")) -> list:
    try:
        values = [kind(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"{flag} {text!r}: a comma-separated list of numbers") from None
    bad = [v for v in values if not low <= v <= high]
    if bad:
        raise ValueError(f"{flag}: {bad} outside [{low}, {high}]")
    return values


def _sweep_plan(a) -> list[dict]:
    from . import sweep

    if not a.out:
        raise ValueError("--sweep needs --out DIR (it writes sweep.json, sweep.md and sweep.png there)")
    if a.centralized:
        raise ValueError("--sweep runs workers; it cannot be --centralized")
    periods = _numbers("--periods", a.periods, int, 1, 60_000)
    drops = _numbers("--drops", a.drops, float, 0.0, 1.0)
    delays = _numbers("--delays", a.delays, float, 0.0, 60_000)
    if a.base_period_ms < 1:
        raise ValueError(f"--base-period-ms {a.base_period_ms}: must be positive")
    return sweep.points(periods, drops, delays, a.base_period_ms)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m envopt.rollout", description=__doc__.split("\n\n")[0])
    p.add_argument("--policy", required=True, help="policy file from python -m envopt.export")
    p.add_argument("--obstacles", type=int, required=True)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep")
    p.add_argument("--deadline-ms", type=int, default=None, help="lockstep: wait this long for the last action (default: the daemon's, 500)")
    p.add_argument("--period-ms", type=int, default=None, help="realtime: step period (default: the daemon's, 50)")
    p.add_argument("--seed", type=int, default=EVALUATE_SEED, help=f"seed of episode 0 (default: {EVALUATE_SEED}, as envopt.evaluate)")
    p.add_argument("--out", default=None, help="folder for results.json and results.md")
    p.add_argument("--endpoint", default=DEFAULT_ENDPOINT)
    p.add_argument("--namespace", default="default")
    p.add_argument("--spawn-daemon", action="store_true", help="start a private daemon from the built envopt binary")
    p.add_argument("--centralized", action="store_true", help="run the policy in this process (the reference), not in workers")
    p.add_argument("--recover-s", type=float, default=120.0, help="how long to wait for a daemon that went away (default: 120 s)")
    p.add_argument("--world", default=None, help="the world's name (default: a fresh ro-<random>)")
    p.add_argument(
        "--external-workers",
        action="store_true",
        help="start no workers: print their command lines and wait for them (on any host that reaches the router)",
    )
    p.add_argument("--start-timeout-s", type=float, default=120.0, help="how long to wait for the workers to come up (default: 120 s)")
    p.add_argument("--max-steps", type=int, default=None, help="episode length limit (default: the scenario's, 500)")
    g = p.add_argument_group("sweep", "--sweep: the same trials under each realtime period and each injected fault (see envopt.sweep)")
    g.add_argument("--sweep", action="store_true", help="run the sweep instead of one rollout; needs --out")
    g.add_argument("--periods", default="10,20,50,100", help="realtime periods to run, ms (default 10,20,50,100)")
    g.add_argument("--drops", default="0.1,0.3,0.5", help="fractions of actions dropped, at --base-period-ms (default 0.1,0.3,0.5)")
    g.add_argument("--delays", default="10,30,100", help="action delays, ms, at --base-period-ms (default 10,30,100)")
    g.add_argument("--base-period-ms", type=int, default=50, help="the realtime period of the drop and delay runs (default 50)")
    g.add_argument("--fault-seed", type=int, default=0, help="seed of the dropped actions")
    a = p.parse_args(argv)
    if a.episodes < 1 or a.obstacles < 1:
        print("envopt.rollout: --episodes and --obstacles must be positive", file=sys.stderr)
        return 2
    config = f"max_steps = {a.max_steps}\n" if a.max_steps is not None else ""
    if a.max_steps is not None and a.max_steps < 1:
        print(f"envopt.rollout: --max-steps {a.max_steps}: must be positive", file=sys.stderr)
        return 2
    if a.sweep:
        try:
            plan = _sweep_plan(a)
        except ValueError as e:
            print(f"envopt.rollout: {e}", file=sys.stderr)
            return 2
    from .daemon import SpawnedDaemon

    try:
        daemon = SpawnedDaemon("--no-state") if a.spawn_daemon else None
    except FileNotFoundError as e:  # --spawn-daemon without a binary
        print(f"envopt.rollout: {e}", file=sys.stderr)
        return 2
    endpoint = daemon.endpoint if daemon else a.endpoint
    seeds = [a.seed + k for k in range(a.episodes)]
    launcher = None
    try:
        if a.sweep:
            from . import sweep

            records = sweep.run(a.policy, a.obstacles, seeds, endpoint, a.namespace, plan, a.fault_seed, config=config)
            meta = {"policy": a.policy, "obstacles": a.obstacles, "seed": a.seed, "trials": a.episodes, "fault_seed": a.fault_seed}
            written = sweep.write(records, a.out, meta)
            print(sweep.table(records))
            print(f"wrote {', '.join(os.path.join(a.out, w) for w in written)}")
            return 0
        if a.centralized:
            from .policy import PolicyFile

            rows = centralized(PolicyFile.load(a.policy), a.obstacles, seeds, endpoint, a.namespace, config)
        else:
            launcher = Launcher(
                a.policy,
                a.obstacles,
                endpoint,
                a.namespace,
                a.mode,
                a.deadline_ms,
                a.period_ms,
                config=config,
                start_timeout=a.start_timeout_s,
                world=a.world,
                spawn_workers=not a.external_workers,
                log=sys.stderr,
            )
            rows = []
            for s in seeds:
                try:
                    rows.append(launcher.episode(s))
                except DaemonUnavailable as e:
                    # Reported at once; the episode is lost, the rollout goes on once the daemon is back.
                    print(f"envopt.rollout: DaemonUnavailable: {e}; waiting for it to come back (episode of seed {s} lost)", file=sys.stderr, flush=True)
                    launcher.recover(timeout=a.recover_s)
    except (ValueError, FileNotFoundError) as e:
        print(f"envopt.rollout: {e}", file=sys.stderr)
        return 2
    except (EnvOptError, TimeoutError, RuntimeError) as e:
        print(f"envopt.rollout: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    finally:
        if launcher is not None:
            launcher.close()
        if daemon:
            daemon.stop()
    results = {a.obstacles: {"learned": summarize(rows)}}
    md = table(results)
    print(md)
    if a.out:
        os.makedirs(a.out, exist_ok=True)
        record = {
            "policy": a.policy,
            "mode": "centralized" if a.centralized else a.mode,
            "seed": a.seed,
            "trials": a.episodes,
            "results": results,
            "episodes": {a.obstacles: {"learned": rows}},
        }
        with open(os.path.join(a.out, "results.json"), "w") as fh:
            json.dump(record, fh, indent=1)
        with open(os.path.join(a.out, "results.md"), "w") as fh:
            fh.write(md + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
