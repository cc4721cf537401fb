"""The paper's evaluation protocol: trained on 10 obstacles, tested on 10..18, 20 trials each.

    python -m envopt.evaluate --checkpoint runs/online/checkpoint.pt --obstacles 10-18 --trials 20 \\
        [--energy-checkpoint runs/energy/checkpoint.pt] [--out eval/]

For every obstacle count, trial t uses seed ``--seed + t`` for every method, so all methods see
the same starts, goals and layouts. The learned policy acts deterministically (the tanh-normal's
location) through the batched env, computed by its exported numpy form
(:class:`envopt.policy.PolicyFile`, the file the workers deploy; equal to the torch actor within
1e-6): with K = 1 each obstacle's action from its own row, as its worker computes it, so that a
lockstep rollout of the exported file (``envopt.rollout``) reproduces every evaluation episode
bit for bit; the baselines are the daemon's own controllers (``none``,
``random``, ``heuristic``, ``heuristic_paper``, ``heuristic_corridor`` offline, ``constructive``) run by ``envopt simulate``. Prints a table of mean ±
std of SPL and PCTSpeed with success rate, collisions and obstacle travel; writes
``results.json``, ``results.md`` and the figures (PNG):

- ``fig_metrics_<scenario>.png``: SPL and PCTSpeed against the number of obstacles, std shaded
  (paper Figs. 2–3);
- ``fig_trajectories.png``: one trial before (``none``) and after optimization, coloured by time
  (Figs. 1 and 4a);
- ``fig_energy.png``: plain against energy-saving policy, SPL, PCTSpeed and obstacle travel
  (Fig. 4b), when ``--energy-checkpoint`` is given.
"""

import argparse
import json
import os
import subprocess
import sys
import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

warnings.filterwarnings("ignore", message=".*PettingZoo.*")

from .. import connection, cpu, trials  # noqa: E402
from ..daemon import find_binary  # noqa: E402
from ..policy import PolicyFile  # noqa: E402
from ..results import KEYS, Episode, Results, Summary, paired_results, paired_table, summarize, table  # noqa: E402, F401 (KEYS: part of this module's interface)
from ..results import episode_row as _episode  # noqa: E402
from . import config as C  # noqa: E402

if TYPE_CHECKING:
    from types import ModuleType

    from ..designer import DesignerFile
    from ..torchrl._batch import WorldBatch

CONTROLLERS = ["none", "random", "heuristic", "heuristic_paper", "heuristic_corridor", "constructive"]
# Online ``heuristic_corridor`` acts exactly as ``heuristic`` (the daemon's controllers/heuristic_corridor.rs):
# left out of online tables unless asked for by name.
OFFLINE_ONLY = ("heuristic_corridor",)


def default_controllers(scenario: str) -> list[str]:
    """The baselines a table of ``scenario`` shows by default."""
    return [c for c in CONTROLLERS if scenario == "offline" or c not in OFFLINE_ONLY]


SCENARIO = {"online": "online_continuous", "offline": "offline_grid"}

# One step's agent positions [n, 2] and obstacles [m, 6].
AgentsAndObstacles = tuple[np.ndarray, np.ndarray]


def parse_counts(text: str) -> list[int]:
    """``10-18`` (every count), ``10,14,18`` or ``10``."""
    try:
        if "-" in text:
            lo, hi = (int(x) for x in text.split("-", 1))
            counts = list(range(lo, hi + 1))
        else:
            counts = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--obstacles: expected N, N-M or N,M,..., got {text!r}") from None
    if not counts or min(counts) < 1:
        raise ValueError(f"--obstacles: expected positive counts, got {text!r}")
    return counts


def run_controller(
    controller: str, scenario: str, obstacles: int, trials: int, seed: int, binary: "str | os.PathLike[str] | None" = None, config: str = ""
) -> list[Episode]:
    """Per-episode metrics of a daemon controller (``envopt simulate --json``); ``config``: a
    scenario TOML (the offline rounds and guidance of the policy it is compared with)."""
    if config:
        import tempfile

        with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as fh:
            fh.write(config)
        try:
            return _run_controller(controller, scenario, obstacles, trials, seed, binary, ["--config", fh.name])
        finally:
            os.unlink(fh.name)
    return _run_controller(controller, scenario, obstacles, trials, seed, binary, [])


def _run_controller(
    controller: str, scenario: str, obstacles: int, trials: int, seed: int, binary: "str | os.PathLike[str] | None", extra: list[str]
) -> list[Episode]:
    cmd = [
        str(binary or find_binary()),
        "simulate",
        "--scenario",
        SCENARIO[scenario],
        "--controller",
        controller,
        "--obstacles",
        str(obstacles),
        "--episodes",
        str(trials),
        "--seed",
        str(seed),
        "--json",
        *extra,
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({done.returncode}): {done.stderr.strip()}")
    rows = [json.loads(line) for line in done.stdout.splitlines() if line.strip()]
    return [_episode(r) for r in rows if not r.get("summary")]


class LearnedPolicy:
    """A checkpoint's policy, acting deterministically."""

    def __init__(self, path: "str | os.PathLike[str]") -> None:
        from .checkpoint import build_networks, load_checkpoint

        state = load_checkpoint(path)
        self.path = path
        self.config = C.TrainConfig.saved(state["config"], path)
        self.policy, _ = build_networks(self.config, state["world_spec"])
        self.policy.load_state_dict(state["policy"])
        self.policy.eval()
        self.frames = state["frames"]
        # Online: the deployed form acts (see the module); the torch actor is kept for callers.
        self.deployed = PolicyFile.from_checkpoint(path) if self.config.scenario == "online" else None

    def rollout(self, obstacles: int, seeds: Sequence[int], endpoint: str, record_state: bool = False) -> tuple[list[Episode], list[AgentsAndObstacles]]:
        """Runs one episode per seed (all in one batched env); per-episode metrics in seed order,
        and the states of the first world per step when ``record_state``."""
        if self.config.scenario == "offline":
            return self._rollout_offline(obstacles, seeds, endpoint), []
        import torch

        from ..torchrl import EnvOptEnv

        env = EnvOptEnv(num_worlds=len(seeds), obstacles=obstacles, endpoint=endpoint, config=self.config.rewards_toml())
        states: list[AgentsAndObstacles] = []
        assert self.deployed is not None  # online: set by __init__
        try:
            td = env.reset_worlds(seeds)
            if record_state:
                states.append(_state(env, 0))
            with torch.no_grad():
                while not env._done.all():
                    td.set(("obstacles", "action"), torch.as_tensor(self.deployed.deployed_actions(td.get(("obstacles", "observation")).numpy())))
                    for _ in range(self.config.action_repeat):  # the decision is held, as in training
                        first_live = not env._done[0]
                        td = env.step(td)["next"].set(("obstacles", "action"), td.get(("obstacles", "action")))
                        if record_state and first_live:
                            states.append(_state(env, 0))
            return finished_episodes(env), states
        finally:
            env.close()

    def _rollout_offline(self, obstacles: int, seeds: Sequence[int], endpoint: str) -> list[Episode]:
        """The designer moves the obstacle whose turn it is by its most likely move."""
        import torch

        from ..torchrl import OfflineEnvOptEnv

        env = OfflineEnvOptEnv(
            num_worlds=len(seeds), obstacles=obstacles, endpoint=endpoint, config=self.config.rewards_toml(), offline=self.config.offline_toml()
        )
        try:
            td = env.reset_worlds(seeds)
            with torch.no_grad():
                while not env._done.all():
                    logits, _ = self.policy(td.get("observation"))
                    td.set("action", logits.argmax(-1))
                    td = env.step(td)["next"]
            return finished_episodes(env)
        finally:
            env.close()


def finished_episodes(env: "WorldBatch") -> list[Episode]:
    """The metrics of the episodes a batched env finished, in world order."""
    return [_episode(s) for _, s in sorted(env.finished, key=lambda ks: ks[0])]


class FilePolicy:
    """An exported policy file (:func:`envopt.policy.load_policy`: the online GNN or the offline
    designer) in the role of a :class:`LearnedPolicy`, without torch: online its episodes are
    the centralized reference's (``envopt.decentralized.launcher.centralized``, the workers'
    arithmetic), offline :func:`envopt.designer.design_rollout`'s."""

    def __init__(self, path: "str | os.PathLike[str]") -> None:
        from ..policy import load_policy

        self.path = path
        self.file: PolicyFile | DesignerFile = load_policy(path)
        meta = self.file.meta
        saved = meta.get("config")
        kind = "online" if isinstance(self.file, PolicyFile) else "offline"
        if isinstance(saved, dict):
            self.config = C.TrainConfig.saved(saved, path)
        else:  # files exported before the settings were written into them: online, the action repeat only
            self.config = C.TrainConfig(scenario="online").update({"action_repeat": int(meta.get("action_repeat", 1))}, path)
        if self.config.scenario != kind:
            raise ValueError(f"{path}: a {'GNN policy' if kind == 'online' else 'designer'} file whose settings say scenario {self.config.scenario!r}")
        self.frames = int(meta.get("frames", 0))

    def rollout(self, obstacles: int, seeds: Sequence[int], endpoint: str, record_state: bool = False) -> tuple[list[Episode], list[AgentsAndObstacles]]:
        """One episode per seed, in seed order (``record_state`` is not offered: no states)."""
        if isinstance(self.file, PolicyFile):
            from ..decentralized.launcher import centralized

            rows = centralized(self.file, obstacles, seeds, endpoint, config=self.config.rewards_toml())
            return [{k: r[k] for k in (*KEYS, "seed")} for r in rows], []
        from ..designer import design_rollout

        return design_rollout(self.file, obstacles, seeds, endpoint, self.config.offline_toml() + self.config.rewards_toml()), []


def _policy(p: "str | os.PathLike[str] | LearnedPolicy | FilePolicy | None") -> "LearnedPolicy | FilePolicy | None":
    """A :class:`LearnedPolicy` or :class:`FilePolicy`, from itself, a checkpoint path or a
    policy file's path (``.npz``; None stays None)."""
    if p is None or isinstance(p, (LearnedPolicy, FilePolicy)):
        return p
    return FilePolicy(p) if os.fspath(p).endswith(".npz") else LearnedPolicy(p)


def _state(env: "WorldBatch", k: int) -> AgentsAndObstacles:
    """Agent positions [n, 2] and obstacles [m, 6] of world ``k`` of a batched env."""
    s = env.client_of(k).state(env.worlds[k])
    return s.agents[:, :2].copy(), s.obstacles


def evaluate(
    checkpoint: "str | os.PathLike[str] | LearnedPolicy | FilePolicy | None",
    counts: Sequence[int],
    trials: int,
    seed: int,
    endpoint: str,
    controllers: Sequence[str] | None = None,
    energy_checkpoint: "str | os.PathLike[str] | LearnedPolicy | FilePolicy | None" = None,
    scenario: str = "online",
    guidance: str | None = None,
) -> tuple[Results, dict[int, dict[str, list[Episode]]]]:
    """{obstacles: {method: summary}} and the per-episode rows. ``checkpoint`` and
    ``energy_checkpoint``: paths or loaded :class:`LearnedPolicy` objects, or None; ``controllers``:
    by default :func:`default_controllers` of ``scenario``."""
    if controllers is None:
        controllers = default_controllers(scenario)
    learned, energy = _policy(checkpoint), _policy(energy_checkpoint)
    if scenario == "offline" and guidance:
        for pol in (learned, energy):
            if pol is not None:
                pol.config.guidance = guidance
    results: Results = {}
    episodes: dict[int, dict[str, list[Episode]]] = {}
    seeds = [seed + t for t in range(trials)]
    # Offline, the baselines navigate with the policy's rounds and guidance (``guidance``: the
    # baselines' without a policy; main sets a policy's own from --guidance).
    either = learned or energy
    scenario_toml = ""
    if scenario == "offline" and either:
        scenario_toml = "[offline]\n" + either.config.offline_toml()
    elif scenario == "offline" and guidance:
        scenario_toml = f'[offline]\nguidance = "{guidance}"\n'
    for m in counts:
        results[m], episodes[m] = {}, {}
        for c in controllers:
            eps = run_controller(c, scenario, m, trials, seed, config=scenario_toml)
            episodes[m][c], results[m][c] = eps, summarize(eps)
        for name, pol in (("learned", learned), ("learned_energy", energy)):
            if pol is not None:
                eps, _ = pol.rollout(m, seeds, endpoint)
                episodes[m][name], results[m][name] = eps, summarize(eps)
    return results, episodes


def figures(results: Results, out: str, scenario: str, trajectory: dict[str, Any] | None = None, energy_at: int | None = None) -> list[str]:
    """Writes the figures of ``results`` into ``out`` (see the module); returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    counts = sorted(results)
    methods = list(results[counts[0]])
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key, label in ((axes[0], "spl", "SPL"), (axes[1], "pct_speed", "PCTSpeed")):
        for name in methods:
            mean = np.array([results[m][name][key]["mean"] for m in counts])
            std = np.array([results[m][name][key]["std"] for m in counts])
            ax.plot(counts, mean, marker="o", label=name)
            ax.fill_between(counts, mean - std, mean + std, alpha=0.15)
        ax.set_xlabel("obstacles")
        ax.set_ylabel(label)
        ax.set_ylim(0, 1.05)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{scenario}: trained on 10 obstacles, {results[counts[0]][methods[0]]['trials']} trials per point")
    fig.tight_layout()
    path = os.path.join(out, f"fig_metrics_{scenario}.png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)
    if trajectory is not None:
        path = os.path.join(out, "fig_trajectories.png")
        plot_trajectories(trajectory, path, plt)
        written.append(path)
    if energy_at is not None and "learned_energy" in results.get(energy_at, {}):
        r = results[energy_at]
        fig, axes = plt.subplots(1, 3, figsize=(10, 3.5))
        for ax, key, label in zip(axes, ("spl", "pct_speed", "obstacle_travel"), ("SPL", "PCTSpeed", "obstacle travel (m)"), strict=True):
            names = ["learned", "learned_energy"]
            ax.bar(
                ["plain", "energy-saving"],
                [r[n][key]["mean"] for n in names],
                yerr=[r[n][key]["std"] for n in names],
                capsize=4,
                color=["tab:blue", "tab:green"],
            )
            ax.set_title(label)
        fig.suptitle(f"energy saving at {energy_at} obstacles")
        fig.tight_layout()
        path = os.path.join(out, "fig_energy.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def plot_trajectories(trajectory: dict[str, Any], path: str, plt: "ModuleType") -> None:
    """trajectory: {"bounds", "before": [(agents [n,2], obstacles [m,6])...], "after": [...]}."""
    from matplotlib.patches import Rectangle

    fig, axes = plt.subplots(1, 2, figsize=(10, 5))
    x0, y0, x1, y1 = trajectory["bounds"]
    for ax, key, title in ((axes[0], "before", "before: unmodified (none)"), (axes[1], "after", "after: learned obstacles")):
        states = trajectory[key]
        T = len(states)
        agents = np.stack([s[0] for s in states])  # [T, n, 2]
        obstacles = np.stack([s[1] for s in states])  # [T, m, 6]
        for o in obstacles[0]:
            ax.add_patch(Rectangle((o[0] - o[4], o[1] - o[5]), 2 * o[4], 2 * o[5], color="0.75", alpha=0.8))
        for o in obstacles[-1]:
            ax.add_patch(Rectangle((o[0] - o[4], o[1] - o[5]), 2 * o[4], 2 * o[5], fill=False, edgecolor="saddlebrown", lw=1.5))
        t = np.arange(T)
        for i in range(agents.shape[1]):
            sc = ax.scatter(agents[:, i, 0], agents[:, i, 1], c=t, cmap="autumn", s=2)
            ax.plot(*agents[0, i], "o", color="k", ms=5, mfc="none")
            ax.plot(*agents[-1, i], "s", color="k", ms=5, mfc="none")
        for j in range(min(5, obstacles.shape[1])):
            ax.scatter(obstacles[:, j, 0], obstacles[:, j, 1], c=t, cmap="autumn", s=1, marker=".")
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_title(f"{title}, {T - 1} steps")
    fig.colorbar(sc, ax=axes, label="step", shrink=0.8)  # pyright: ignore[reportPossiblyUnboundVariable] -- a trajectory has agents
    fig.savefig(path, dpi=110)
    plt.close(fig)


def trajectory_pair(policy: LearnedPolicy, obstacles: int, seed: int, endpoint: str, binary: "str | os.PathLike[str] | None" = None) -> dict[str, Any]:
    """States per step of one trial: unmodified (from ``envopt simulate --trajectory``) and learned."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "t.jsonl")
        cmd = [
            str(binary or find_binary()),
            "simulate",
            "--scenario",
            "online_continuous",
            "--controller",
            "none",
            "--obstacles",
            str(obstacles),
            "--seed",
            str(seed),
            "--trajectory",
            path,
        ]
        subprocess.run(cmd, check=True, capture_output=True, timeout=300)
        lines = [json.loads(x) for x in open(path)]
    header = lines[0]
    halves = np.array(header["obstacle_half_extents"])
    before = [(np.array(s["agents"]), np.hstack([np.array(s["obstacles"]), np.zeros((len(halves), 2)), halves])) for s in lines[1:]]
    _, after = policy.rollout(obstacles, [seed], endpoint, record_state=True)
    return {"bounds": header["bounds"], "before": before, "after": after}


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m envopt.evaluate", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--checkpoint", help="trained policy (from python -m envopt.train); baselines only without it")
    p.add_argument("--energy-checkpoint", help="energy-saving policy to compare with (Fig. 4b)")
    p.add_argument("--policy", help="an exported policy file (python -m envopt.export; policies/), evaluated without torch, instead of --checkpoint")
    p.add_argument("--energy-policy", help="an exported energy-saving policy file, instead of --energy-checkpoint")
    p.add_argument("--energy-at", type=int, default=14, help="obstacle count of the energy comparison (default: 14, as the paper)")
    p.add_argument("--scenario", choices=["online", "offline"], default=None, help="default: the checkpoint's")
    p.add_argument("--obstacles", default="10-18", help="counts to test: N, N-M or N,M,... (default: 10-18)")
    p.add_argument("--trials", type=int, default=20, help="trials per count (default: 20)")
    trials.add_arguments(p)
    p.add_argument(
        "--guidance",
        choices=["astar", "straight"],
        default=None,
        help="offline: how the agents navigate the designed layout, for the policy and the baselines alike (default: the policy's own, else the scenario's, astar)",
    )
    p.add_argument(
        "--controllers",
        default=None,
        help=f"baselines, comma-separated, of {','.join(CONTROLLERS)} (default: all; online without {','.join(OFFLINE_ONLY)}, which acts as heuristic there)",
    )
    p.add_argument("--out", default="eval", help="folder for results and figures (default: eval)")
    p.add_argument("--no-figures", action="store_true")
    connection.add_arguments(p, namespace=False, spawn_daemon=True)
    a = p.parse_args(argv)
    try:
        counts = parse_counts(a.obstacles)
        if a.trials < 1:
            raise ValueError(f"--trials must be positive, got {a.trials}")
        a.seed = trials.resolve(a.split, a.seed)
        controllers = None if a.controllers is None else [c for c in a.controllers.split(",") if c]
        bad = [c for c in controllers or [] if c not in CONTROLLERS]
        if bad:
            raise ValueError(f"--controllers: unknown {bad} (known: {CONTROLLERS})")
        for file, ckpt in (("--policy", "--checkpoint"), ("--energy-policy", "--energy-checkpoint")):
            if getattr(a, file[2:].replace("-", "_")) and getattr(a, ckpt[2:].replace("-", "_")):
                raise ValueError(f"{file} and {ckpt} both given: one policy each")
        learned = FilePolicy(a.policy) if a.policy else _policy(a.checkpoint)
        energy = FilePolicy(a.energy_policy) if a.energy_policy else _policy(a.energy_checkpoint)
        loaded = {p.path: p.config.scenario for p in (learned, energy) if p is not None}
        if len(set(loaded.values())) > 1:
            raise ValueError(f"the policy and the energy-saving policy are of different scenarios: {loaded}")
        scenario = a.scenario or next(iter(loaded.values()), "online")
        for path, theirs in loaded.items():
            if theirs != scenario:
                raise ValueError(f"{path} holds a {theirs} policy, not {scenario}")
        if controllers is None:
            controllers = default_controllers(scenario)
        if a.guidance is not None and scenario != "offline":
            raise ValueError("--guidance is an offline setting (how the agents navigate the designed grid)")
    except (ValueError, FileNotFoundError) as e:
        print(f"envopt.evaluate: {e}", file=sys.stderr)
        return 2
    if not all(isinstance(x, FilePolicy) for x in (learned, energy) if x is not None):
        import torch

        cpu.pin_torch()
        torch.set_num_threads(2)
    conn = connection.connect(a, "envopt.evaluate")
    if conn is None:
        return 2
    endpoint = conn.endpoint
    either = learned or energy
    guidance = None if scenario != "offline" else a.guidance or (either.config.guidance if either else "astar")
    try:
        try:
            results, episodes = evaluate(learned, counts, a.trials, a.seed, endpoint, controllers, energy, scenario, a.guidance)
        except ValueError as e:  # a policy that does not fit the worlds (a designer's grid width)
            print(f"envopt.evaluate: {e}", file=sys.stderr)
            return 2
        os.makedirs(a.out, exist_ok=True)
        md = table(results)
        diffs = paired_results(episodes)
        if diffs:
            md += "\n\nPaired on the same trials (seeds), learned − method, mean with its 95 % t interval:\n\n" + paired_table(diffs)
        print(md)
        with open(os.path.join(a.out, "results.json"), "w") as fh:
            json.dump(
                {
                    "checkpoint": a.checkpoint,
                    "energy_checkpoint": a.energy_checkpoint,
                    "policy": a.policy,
                    "energy_policy": a.energy_policy,
                    "seed": a.seed,
                    "trials": a.trials,
                    "split": trials.split_of(a.seed, a.trials),
                    "guidance": guidance,
                    "cpu": cpu.status(),
                    "results": results,
                    "paired": diffs,
                    "episodes": episodes,
                },
                fh,
                indent=1,
            )
        with open(os.path.join(a.out, "results.md"), "w") as fh:
            fh.write(md + "\n")
        if not a.no_figures:
            traj = None
            if isinstance(learned, LearnedPolicy) and scenario == "online":
                traj = trajectory_pair(learned, counts[0], a.seed, endpoint)
            for path in figures(results, a.out, scenario, traj, a.energy_at if energy is not None else None):
                print(f"wrote {path}")
    finally:
        conn.close()
    return 0


if __name__ == "__main__":
    from ..cpu import reexec_pinned

    reexec_pinned("python -m envopt.evaluate")
    sys.exit(main())
