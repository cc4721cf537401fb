# envopt's offline task for BenchMARL (EnvOptTask.OFFLINE.get_from_yaml()): the centralized
# designer of the offline scenario as the one agent ("designer") of the group "agents"; it
# moves the obstacle whose turn it is (discrete: stay, +x, -x, +y, -y) and sees the design grid's
# planes, flattened. Checked against envopt.benchmarl.OfflineConfig.

# The daemon: one that runs already (`envopt serve --listen ENDPOINT`), or, with
# spawn_daemon: true, a private one per env (found as ENVOPT_BIN, or the wheel's `envopt`).
endpoint: tcp/127.0.0.1:7447
namespace: default
spawn_daemon: false
# Seconds a daemon request may take.
timeout: 10.0

# The world: obstacles per world (an episode is the grid's design turns, rounds x obstacles).
obstacles: 10
# More keys of the [offline] table (e.g. "rounds = 3"), and further tables (e.g. "[rewards]\n...").
offline: ""
config: ""
