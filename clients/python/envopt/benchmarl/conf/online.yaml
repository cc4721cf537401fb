# envopt's online task for BenchMARL (EnvOptTask.ONLINE.get_from_yaml()): the obstacles of
# envopt.torchrl.EnvOptEnv as the agents of the group "agents", continuous actions.
# Checked against envopt.benchmarl.OnlineConfig.

# The daemon: one that runs already (`envopt serve --listen ENDPOINT`), or, with
# spawn_daemon: true, a private one per env (found as ENVOPT_BIN, or the wheel's `envopt`).
endpoint: tcp/127.0.0.1:7447
namespace: default
spawn_daemon: false
# Seconds a daemon request may take.
timeout: 10.0

# The world: obstacles (the agents) per world, and the episode's length in steps (also
# BenchMARL's evaluation rollout length).
obstacles: 10
max_steps: 500
# More TOML for the world, after the [online] table (e.g. "[rewards]\n...").
config: ""
