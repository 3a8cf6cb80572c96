"""``robocrane cache info|clean|warm``: numba's cache of robocrane's kernels.

* ``info``: the stamp directory this environment uses, what its stamp covers, and the
  directories of other stamps (never read; see :mod:`robocrane._numba_cache`);
* ``clean``: remove those other directories (and numba files left in the package's
  ``__pycache__`` by older versions) — only the current stamp's directory stays;
* ``warm``: compile what the main jobs use (:mod:`robocrane.apps.warm`).

Each takes ``--json`` (one JSON object on stdout).
"""

from __future__ import annotations

import argparse
import io
import json
from typing import Any


def _mib(n: int) -> str:
    return f"{n / 2**20:.1f} MiB"


def _cmd_info(args: argparse.Namespace) -> int:
    from robocrane._numba_cache import info

    data = info()
    if args.json:
        print(json.dumps(data))
        return 0
    env = data["environment"]
    lines = [
        f"cache directory  {data['directory']} ({_mib(data['bytes'])})",
        f"stamp            {data['stamp']}: {len(data['compiled_modules'])} modules with "
        f"compiled code, {data['closure_modules']} with their imports",
        f"compiled for     numba {env['numba']}, llvmlite {env['llvmlite']}, numpy "
        f"{env['numpy']}, Python {env['python'].split()[1]}, CPU {env['cpu']}",
        f"other stamps     {len(data['stale'])} "
        f"({_mib(sum(s['bytes'] for s in data['stale']))}; never read, "
        "'robocrane cache clean' removes them)",
    ]
    if data["legacy_files"]:
        lines.append(f"old in-tree      {data['legacy_files']} files in the package's "
                     f"__pycache__ ({_mib(data['legacy_bytes'])}; 'clean' removes them)")
    print("\n".join(lines))
    return 0


def _cmd_clean(args: argparse.Namespace) -> int:
    from robocrane._numba_cache import clean

    data = clean()
    if args.json:
        print(json.dumps(data))
    else:
        print(f"removed {len(data['removed'])} stale stamp director"
              f"{'y' if len(data['removed']) == 1 else 'ies'} and {data['legacy_files']} old "
              f"in-tree files ({_mib(data['bytes'])}); kept {data['kept']}")
    return 0


def _cmd_warm(args: argparse.Namespace) -> int:
    from robocrane.apps.warm import warm

    if args.json:
        data = warm(io.StringIO())
        print(json.dumps(data))
    else:
        warm()
    return 0


def register(subparsers: Any) -> None:
    """Add the ``cache`` verb and its sub-commands to the main parser."""
    sp = subparsers.add_parser("cache", help="numba's cache of robocrane's compiled kernels",
                               description="numba's cache of robocrane's compiled kernels")
    sub = sp.add_subparsers(dest="cache_command", required=True, parser_class=type(sp))
    for name, func, help_ in (
            ("info", _cmd_info, "where the compiled kernels are cached and what the stamp covers"),
            ("clean", _cmd_clean, "remove the cache directories of other stamps"),
            ("warm", _cmd_warm, "compile what the main jobs use (about a minute, once)")):
        p = sub.add_parser(name, help=help_, description=help_)
        p.set_defaults(func=func)
        p.add_argument("--json", action="store_true", help="print one JSON object")
