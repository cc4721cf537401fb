"""PettingZoo's own conformance tests, unmodified, on the environments."""

import contextlib
import os
import tkinter

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, seed_test

from envopt.pettingzoo import offline_v0, online_v0
from envopt.pettingzoo import render as R


@pytest.fixture
def endpoint(daemon):
    return daemon.endpoint


@contextlib.contextmanager
def env_factory(make):
    """An ``env_fn`` for PettingZoo's seed tests, and the envs it made, closed on exit."""
    made = []

    def env_fn():
        made.append(make())
        return made[-1]

    try:
        yield env_fn, made
    finally:
        for e in made:
            e.close()


def test_parallel_api(endpoint):
    with contextlib.closing(online_v0.parallel_env(obstacles=12, endpoint=endpoint)) as env:
        parallel_api_test(env, num_cycles=300)


def test_parallel_seed(endpoint):
    with env_factory(lambda: online_v0.parallel_env(obstacles=10, endpoint=endpoint)) as (env_fn, made):
        parallel_seed_test(env_fn, num_cycles=50)
    assert len(made) >= 2


def test_spaces_are_stable_and_observations_fit(endpoint):
    env = online_v0.parallel_env(obstacles=14, endpoint=endpoint)
    try:
        assert len(env.possible_agents) == 14
        a = env.possible_agents[3]
        assert env.observation_space(a) is env.observation_space(a)
        assert env.action_space(a) is env.action_space(a)
        obs, infos = env.reset(seed=5)
        for agent, o in obs.items():
            assert env.observation_space(agent).contains(o), agent
        again, _ = env.reset(seed=5)
        for agent in obs:
            np.testing.assert_array_equal(obs[agent], again[agent])
        acts = {ag: env.action_space(ag).sample() for ag in env.agents}
        o2, r, term, trunc, info = env.step(acts)
        assert set(o2) == set(env.possible_agents) and all(isinstance(v, float) for v in r.values())
    finally:
        env.close()


def test_rgb_array_render(endpoint):
    env = online_v0.parallel_env(obstacles=10, endpoint=endpoint, render_mode="rgb_array")
    try:
        env.reset(seed=1)
        for _ in range(5):
            env.step({ag: np.zeros(2, np.float32) for ag in env.agents})
        img = env.render()
        assert img.dtype == np.uint8 and img.shape == (400, 400, 3)
        # Obstacles (grey), agents (red) and goals (green) are all drawn.
        colors = {tuple(c) for c in img.reshape(-1, 3)[::7]}
        assert (120, 120, 130) in colors and (200, 60, 50) in colors and (40, 150, 60) in colors
    finally:
        env.close()


def test_spawn_daemon_in_one_line():
    env = online_v0.parallel_env(spawn_daemon=True)
    try:
        obs, _ = env.reset(seed=0)
        assert len(obs) == 10
    finally:
        env.close()
    assert env._daemon is None


def test_offline_api(endpoint):
    with contextlib.closing(offline_v0.env(obstacles=10, endpoint=endpoint)) as env:
        api_test(env, num_cycles=200)


def test_offline_seed(endpoint):
    with env_factory(lambda: offline_v0.env(obstacles=10, endpoint=endpoint)) as (env_fn, made):
        seed_test(env_fn, num_cycles=50)
    assert len(made) >= 2


def test_offline_episode_ends_with_the_navigation_reward(endpoint):
    env = offline_v0.env(obstacles=10, endpoint=endpoint)
    try:
        env.reset(seed=3)
        turns = 0
        for _agent in env.agent_iter(max_iter=200):
            obs, reward, term, trunc, info = env.last()
            assert obs.shape == (4 + 2 * 4, 8, 8)  # 4 shared planes, a start and a goal plane per agent
            if term or trunc:
                final = reward, info
                env.step(None)
                continue
            env.step(0)  # stay
            turns += 1
        assert turns == 20  # 2 rounds of 10 obstacles
        reward, info = final
        # SPL + PCTSpeed of the navigation that followed the design rounds.
        assert 0.0 <= reward <= 2.0 and "envopt_episode" in info and "episode" not in info, info
    finally:
        env.close()


def test_max_cycles_the_aec_form_and_np_random(endpoint):
    """PettingZoo's ``max_cycles_test``, unmodified, on a module whose ``parallel_env`` and
    ``env`` reach the test's daemon; ``env`` is the AEC form (``parallel_to_aec``)."""
    from types import SimpleNamespace

    from pettingzoo.test import api_test, max_cycles_test

    made = []

    def tracked(make):
        def fn(**kwargs):
            made.append(make(obstacles=4, endpoint=endpoint, **kwargs))
            return made[-1]

        return fn

    try:
        max_cycles_test(SimpleNamespace(parallel_env=tracked(online_v0.parallel_env), env=tracked(online_v0.env)))
        api_test(tracked(online_v0.env)(max_cycles=30), num_cycles=100)
        p = tracked(online_v0.parallel_env)(max_cycles=3)
        p.reset(seed=4)
        first = p.np_random.integers(1 << 30)
        p.reset(seed=4)
        assert p.np_random.integers(1 << 30) == first, "reset(seed) reseeds np_random"
        for _ in range(3):
            _, _, terms, truncs, infos = p.step({a: np.zeros(2, np.float32) for a in p.agents})
        assert all(truncs.values()) and not any(terms.values()) and p.agents == []
        summary = infos["obstacle_0"]["envopt_episode"]
        assert summary["steps"] == 3 and "episode" not in infos["obstacle_0"], infos["obstacle_0"]
    finally:
        for e in made:
            e.close()
    with pytest.raises(ValueError, match="max_cycles"):
        online_v0.parallel_env(max_cycles=0, endpoint=endpoint)
    with pytest.raises(ValueError, match="once"):
        online_v0.parallel_env(max_cycles=5, config="max_steps = 9\n", endpoint=endpoint)


def test_state_and_finite_observation_bounds(endpoint):
    """PettingZoo's ``state_test``, unmodified; the observation space's bounds are finite (the
    spec's), so SuperSuit's ``normalize_obs_v0`` takes the env."""
    from pettingzoo.test import state_test

    envs = [online_v0.env(obstacles=4, endpoint=endpoint, max_cycles=20), online_v0.parallel_env(obstacles=4, endpoint=endpoint, max_cycles=20)]
    try:
        state_test(*envs, num_cycles=10)
        p = envs[1]
        space = p.observation_space("obstacle_0")
        assert np.isfinite(space.low).all() and np.isfinite(space.high).all() and (space.high > 10).all()
        n, m = int(p.spec["agents"]), len(p.possible_agents)
        assert p.state_space.shape == (7 * n + 6 * m,) and p.state().shape == p.state_space.shape
        supersuit = pytest.importorskip("supersuit")
        normalized = supersuit.normalize_obs_v0(p)
        obs, _ = normalized.reset(seed=2)
        assert all(((0.0 <= o) & (o <= 1.0)).all() for o in obs.values())
    finally:
        for e in envs:
            e.close()


@pytest.fixture(scope="session")
def xvfb_display():
    """A virtual X display (Xvfb, Debian's xvfb) for the windows of render_mode="human", for the
    whole session. It is not stopped by the tests: Tk keeps its connection to a display after its
    windows are gone, and exits the process (XIO error) if that display dies. Xvfb gets SIGTERM
    when this process ends (PR_SET_PDEATHSIG)."""
    import shutil
    import subprocess
    import time

    from envopt.daemon import _die_with_parent

    if shutil.which("Xvfb") is None:
        pytest.skip("Xvfb is not installed (.ci/run installs Debian's xvfb)")
    for number in range(91, 120):
        if not os.path.exists(f"/tmp/.X11-unix/X{number}") and not os.path.exists(f"/tmp/.X{number}-lock"):
            break
    proc = subprocess.Popen(
        ["Xvfb", f":{number}", "-screen", "0", "800x600x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        preexec_fn=_die_with_parent,
    )
    deadline = time.monotonic() + 20
    while not os.path.exists(f"/tmp/.X11-unix/X{number}"):
        assert proc.poll() is None and time.monotonic() < deadline, "Xvfb did not start within 20 s"
        time.sleep(0.05)
    return f":{number}"


@pytest.fixture
def xvfb(xvfb_display, monkeypatch):
    """The session's virtual display as DISPLAY, for one test."""
    monkeypatch.setenv("DISPLAY", xvfb_display)
    return xvfb_display


def assert_shown(window, frame):
    """The window's image is ``frame``, pixel for pixel."""
    photo = window._photo
    ppm = photo.tk.call(photo.name, "data", "-format", "ppm")  # the pixels Tk holds, as PPM
    header = f"P6\n{frame.shape[1]} {frame.shape[0]}\n255\n".encode()
    assert ppm.startswith(header), ppm[:20]
    shown = np.frombuffer(ppm[len(header) :], np.uint8).reshape(frame.shape)
    assert np.array_equal(shown, frame), f"{int((shown != frame).any(axis=2).sum())} pixels differ"


def test_a_human_env_that_cannot_connect_closes_its_window(xvfb, monkeypatch):
    import envopt
    from envopt.daemon import free_endpoint

    opened = []

    class Recorded(R.Window):
        def __init__(self, *args):
            super().__init__(*args)
            opened.append(self)

    monkeypatch.setattr(R, "Window", Recorded)
    with pytest.raises(envopt.DaemonUnavailable):
        online_v0.parallel_env(obstacles=4, endpoint=free_endpoint(), render_mode="human", timeout=1.0)
    assert len(opened) == 1 and opened[0]._root is None, "the window outlived the failed env"


def test_render_test_human_and_rgb_array(endpoint, xvfb):
    """PettingZoo's ``render_test``, unmodified, on both envs (it opens a "human" env first, so it
    needs a display: Xvfb here); the window shows the frame that ``rgb_array`` draws."""
    from pettingzoo.test import render_test

    made = []

    def tracked(make, **fixed):
        def fn(render_mode=None):
            made.append(make(endpoint=endpoint, render_mode=render_mode, **fixed))
            return made[-1]

        return fn

    try:
        render_test(tracked(online_v0.env, obstacles=4, max_cycles=50))
        render_test(tracked(offline_v0.env, obstacles=4))
        # The window holds the frame rgb_array would return (same world, same moment), after a
        # step of the online env and after a move of the offline one.
        online = tracked(online_v0.parallel_env, obstacles=4)("human")
        online.reset(seed=2)
        online.step({a: np.full(2, 0.05, np.float32) for a in online.agents})
        assert online._window._root.winfo_viewable() == 1, "the window is not on the display"
        agents, obstacles = online._state()
        assert_shown(online._window, R.draw(online.spec["bounds"], agents, obstacles, [np.array([t[i] for t in online._trails]) for i in range(len(agents))]))
        offline = tracked(offline_v0.raw_env, obstacles=4)("human")
        offline.reset(seed=2)
        for _ in range(3):
            offline.step(1)
        s = offline.client.state(offline.world)
        assert_shown(offline._window, R.draw(offline.spec["bounds"], s.agents, s.obstacles))
        root = online._window._root
        online.close()
        with pytest.raises(tkinter.TclError):
            root.winfo_exists()  # close() destroyed the window
    finally:
        for e in made:
            e.close()


def test_human_render_without_a_display_names_rgb_array(endpoint, monkeypatch, daemon):
    """No display: a clear NoDisplay naming rgb_array, raised before any world is created."""
    import envopt

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with envopt.Client(endpoint) as client:
        before = client.worlds()
        for make in (online_v0.parallel_env, offline_v0.env):
            with pytest.raises(envopt.NoDisplay, match='render_mode="rgb_array"'):
                make(obstacles=4, endpoint=endpoint, render_mode="human")
        assert client.worlds() == before
    with pytest.raises(ValueError, match="'human' or 'rgb_array'"):
        online_v0.parallel_env(obstacles=4, endpoint=endpoint, render_mode="ansi")


def test_performance_benchmark_and_offline_max_cycles(endpoint, capsys):
    """PettingZoo's ``performance_benchmark`` (5 s of random turns each) on both AEC envs, and
    offline ``max_cycles``: the number of design rounds. (``bombardment_test`` is not run: it
    checks the return value of ``env.step``, which is ``None`` in PettingZoo's AEC API, against
    the observation space, so it fails every AEC env.)"""
    from pettingzoo.test import performance_benchmark

    for env in (online_v0.env(obstacles=4, endpoint=endpoint, max_cycles=50), offline_v0.env(obstacles=4, endpoint=endpoint)):
        with contextlib.closing(env):
            performance_benchmark(env)
    turns = [float(line.split()[0]) for line in capsys.readouterr().out.splitlines() if line.endswith("turns per second")]
    assert len(turns) == 2 and min(turns) > 10, turns
    with contextlib.closing(offline_v0.env(obstacles=4, endpoint=endpoint, max_cycles=3)) as env:
        env.reset(seed=1)
        moves = 0
        for _agent in env.agent_iter(max_iter=100):
            _, _, term, trunc, info = env.last()
            if term or trunc:
                env.step(None)
                continue
            env.step(0)
            moves += 1
        assert moves == 3 * 4 and "envopt_episode" in info, (moves, info)
    with pytest.raises(ValueError, match="rounds"):
        offline_v0.env(obstacles=4, endpoint=endpoint, max_cycles=10_001)
