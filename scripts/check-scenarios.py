#!/usr/bin/env python3
"""Validates scenario files against the scenario JSON Schema with an outside validator.

Every shipped scenario (scenarios/**/*.toml), parsed by Python's tomllib, must validate with
PyPI `jsonschema`; every broken example (tests/schema/broken/*.toml) must fail, with the error
its header names:

    # expect: KEYWORD at KEY.PATH

(`additionalProperties at plant`, `maximum at link.loss`, `exclusiveMinimum at ch3.eta.3`: the
JSON Schema keyword that refuses it and the dotted path of the refused value, array indices
included).

The schema is `SUPERVISOR schema` with --supervisor, else the file given with --schema
(default docs/scenario.schema.json). Exit 0 when all hold, 1 when one does not, 2 on bad
usage.

    python3 -m venv /tmp/venv && /tmp/venv/bin/pip install jsonschema
    /tmp/venv/bin/python scripts/check-scenarios.py --supervisor target/release/supervisor
"""

import argparse
import json
import pathlib
import re
import subprocess
import sys
import tomllib

import jsonschema

ROOT = pathlib.Path(__file__).resolve().parent.parent
EXPECT = re.compile(r"^#\s*expect:\s*(\w+)\s+at\s+(\S+)\s*$", re.MULTILINE)


def load_schema(args):
    if args.supervisor:
        out = subprocess.run([args.supervisor, "schema"], check=True, capture_output=True, text=True)
        return json.loads(out.stdout), f"`{args.supervisor} schema`"
    return json.loads((ROOT / args.schema).read_text()), str(args.schema)


def dotted(path):
    return ".".join(str(p) for p in path)


def flatten(errors):
    """The errors and, for anyOf/oneOf, the errors of each form, depth first."""
    for e in errors:
        yield e
        yield from flatten(e.context)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    src = p.add_mutually_exclusive_group()
    src.add_argument("--supervisor", help="the supervisor binary whose `schema` verb gives the schema")
    src.add_argument("--schema", default="docs/scenario.schema.json", help="a schema file")
    args = p.parse_args()

    schema, source = load_schema(args)
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    validator = cls(schema)
    failed = 0
    refused = 0

    shipped = sorted((ROOT / "scenarios").rglob("*.toml"))
    for f in shipped:
        doc = tomllib.loads(f.read_text())
        errors = sorted(validator.iter_errors(doc), key=lambda e: list(map(str, e.absolute_path)))
        for e in errors:
            print(f"{f.relative_to(ROOT)}: key `{dotted(e.absolute_path)}`: {e.message}")
        failed += bool(errors)

    broken = sorted((ROOT / "tests" / "schema" / "broken").glob("*.toml"))
    for f in broken:
        text = f.read_text()
        m = EXPECT.search(text)
        if not m:
            print(f"{f.relative_to(ROOT)}: no `# expect: KEYWORD at KEY` line")
            failed += 1
            continue
        keyword, key = m.groups()
        errors = list(flatten(validator.iter_errors(tomllib.loads(text))))
        if not any(e.validator == keyword and dotted(e.absolute_path) == key for e in errors):
            got = "; ".join(f"{e.validator} at {dotted(e.absolute_path) or '<root>'}" for e in errors) or "valid"
            print(f"{f.relative_to(ROOT)}: expected {keyword} at {key}, got: {got}")
            failed += 1
        else:
            refused += 1

    if not shipped or not broken:
        print(f"found {len(shipped)} shipped scenarios and {len(broken)} broken examples; expected some of each")
        return 1
    verdict = "FAILED" if failed else "ok"
    print(
        f"{verdict}: {len(shipped)} shipped scenarios against {source} (jsonschema {jsonschema_version()}, "
        f"{cls.__name__}); {refused} of {len(broken)} broken examples refused as expected; {failed} failures"
    )
    return 1 if failed else 0


def jsonschema_version():
    from importlib.metadata import version

    return version("jsonschema")


if __name__ == "__main__":
    sys.exit(main())
