"""Checks a Compose file against the Compose Specification's JSON schema (make lint):

    python scripts/check_compose.py SCHEMA.json docker/compose.yaml

Variables are interpolated first, as ``docker compose`` does, each ``${NAME:-default}`` by its
default (a bare ``${NAME}`` is refused: the file must run without an environment); then the
document is validated. Exit 0 when it conforms, 1 with every violation otherwise.
"""

import json
import re
import sys

import jsonschema
import yaml

VARIABLE = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(:?-([^}]*))?\}")


def interpolate(text: str) -> str:
    def default(m: re.Match) -> str:
        if m.group(2) is None:
            raise ValueError(f"${{{m.group(1)}}} has no default")
        return m.group(3)

    return VARIABLE.sub(default, text)


def main(argv: list[str]) -> int:
    schema_path, compose_path = argv[1], argv[2]
    with open(schema_path) as fh:
        schema = json.load(fh)
    with open(compose_path) as fh:
        try:
            document = yaml.safe_load(interpolate(fh.read()))
        except ValueError as e:
            print(f"{compose_path}: {e}", file=sys.stderr)
            return 1
    validator = jsonschema.Draft7Validator(schema)
    errors = sorted(validator.iter_errors(document), key=lambda e: list(e.absolute_path))
    for e in errors:
        where = "/".join(str(p) for p in e.absolute_path) or "(top)"
        print(f"{compose_path}: {where}: {e.message}", file=sys.stderr)
    if not errors:
        services = ", ".join(document.get("services", {}))
        print(f"{compose_path}: conforms to the Compose Specification schema (services: {services})")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
