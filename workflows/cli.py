"""The command-line flags every workflow shares.

``--dx``, ``--t-end``, ``--dt``, ``--max-steps``, ``--output-dir``, ``--config FILE`` and
``--set section.key=value`` (repeatable). A workflow adds its own flags and maps the common ones
onto its config sections in :func:`scene_overrides`.
"""
from __future__ import annotations

import argparse


def add_common_args(p: argparse.ArgumentParser, *, default_output: str) -> argparse.ArgumentParser:
    p.add_argument("--dx", type=float, default=None, help="particle spacing / element size [m]")
    p.add_argument("--t-end", type=float, default=None, help="end time [s]")
    p.add_argument("--dt", type=float, default=None, help="time step [s]; implies fluid.dt_mode = \"fixed\"")
    p.add_argument("--max-steps", type=int, default=None, help="stop after this many steps")
    p.add_argument("--output-dir", default=default_output, help="output folder (created)")
    p.add_argument("--config", default=None, metavar="FILE", help="scene TOML file")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="SECTION.KEY=VALUE", help="override one config key (repeatable)")
    return p
