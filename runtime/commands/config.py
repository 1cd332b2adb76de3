"""``npmo config schema``: the runtime config's JSON schema, for editors (YAML language servers
validate and complete ``configs/*.yaml`` against it: ``# yaml-language-server: $schema=FILE``)."""

from __future__ import annotations

import argparse
import json
import sys

from npmo.atomic import write_new_text

from ._common import refuse_existing


def register(sub) -> None:
    p = sub.add_parser("config", help="the runtime config's JSON schema (for editors)",
                       description="Tools for the runtime config files (configs/sim.yaml, configs/ur3_sr300.yaml).")
    what = p.add_subparsers(dest="what", metavar="WHAT")
    what.required = True
    s = what.add_parser("schema", help="write the runtime config's JSON schema",
                        description="Write the JSON schema of a runtime config file: every key, its type, range, "
                                    "default and unit.")
    s.add_argument("-o", "--output", metavar="FILE.json", help="write it here (never overwritten; default: stdout)")
    s.set_defaults(func=run_schema)


def run_schema(args: argparse.Namespace) -> int:
    from npmo.runtime.config import json_schema

    refuse_existing(args.output)
    text = json.dumps(json_schema(), indent=2) + "\n"
    if args.output:
        write_new_text(args.output, text)
        print(f"schema: {args.output}")
    else:
        sys.stdout.write(text)
    return 0
