"""`make setup`'s install: clients/python's dependencies and the named extras, with the checkout's
package put on the path by a .pth file (what an editable install does), without building the
wheel. The wheel compiles and carries the daemon (see clients/python/pyproject.toml); a
checkout uses its own `target/release/envopt` instead, built by `make build`.

    python scripts/dev_venv.py clients/python test,torch,sb3,ray
"""

import pathlib
import subprocess
import sys
import sysconfig
import tomllib

if len(sys.argv) not in (2, 3):
    sys.exit("usage: python scripts/dev_venv.py PROJECT_DIR [EXTRA,EXTRA...]")
root = pathlib.Path(sys.argv[1]).resolve()
extras = [e for e in (sys.argv[2] if len(sys.argv) > 2 else "").split(",") if e]
project = tomllib.loads((root / "pyproject.toml").read_text())["project"]
unknown = [e for e in extras if e not in project["optional-dependencies"]]
if unknown:
    sys.exit(f"dev_venv: no extra {unknown} in {root / 'pyproject.toml'}")
requirements = list(project["dependencies"]) + [r for e in extras for r in project["optional-dependencies"][e]]
pip = [sys.executable, "-m", "pip", "--disable-pip-version-check"]
# An installed envopt-zenoh (its own copy of the package and of the daemon in bin/) would shadow
# the checkout; so would the editable install named envopt of a venv older than the rename.
subprocess.run([*pip, "uninstall", "--quiet", "--yes", "envopt", "envopt-zenoh"], check=False, capture_output=True)
installed = subprocess.run([*pip, "install", "--quiet", *requirements], check=False)
if installed.returncode != 0:
    sys.exit(f"dev_venv: pip could not install {root}'s dependencies (exit {installed.returncode})")
(pathlib.Path(sysconfig.get_paths()["purelib"]) / "envopt_checkout.pth").write_text(f"{root}\n")
