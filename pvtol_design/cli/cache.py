"""``pvtol-design cache``: show or empty the folder of numba-compiled loops.

The folder (`pvtol_design.simulation.compile_cache.cache_dir`) holds one generated module per
compiled loop and numba's cache entries next to it; deleting it only costs the next runs a
compile. This job imports neither numba nor python-control.
"""

from __future__ import annotations

import argparse
import json

from pvtol_design.cli import app as cli


def _add_cache_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--info", action="store_true", help="print the folder, its loop modules, compiled entries and size")
    group.add_argument("--clear", action="store_true", help="delete everything in the folder")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    parser.epilog = (
        "The folder is $PVTOL_DESIGN_CACHE_DIR if set, else the platform's user cache folder "
        "(~/.cache/pvtol_design on Linux)."
    )


def _run_cache(args: argparse.Namespace) -> int:
    from pvtol_design.simulation import compile_cache

    if args.clear:
        try:
            removed = compile_cache.clear()
        except OSError as exc:
            return cli.error(f"cannot clear {compile_cache.cache_dir()}: {exc.strerror or exc}")
        result = {"path": str(compile_cache.cache_dir()), "removed_files": removed}
        print(json.dumps(result) if args.json else f"removed {removed} files from {result['path']}")
        return 0
    info = compile_cache.info()
    if args.json:
        print(json.dumps(info))
    else:
        print(f"compile cache: {info['path']}{'' if info['exists'] else ' (not created yet)'}")
        print(f"  loop modules:     {info['loop_modules']}")
        print(f"  compiled entries: {info['compiled_entries']} (numba index files)")
        print(f"  size:             {info['bytes'] / 1e6:.3g} MB")
    return 0


cli.register_subcommand("cache", _add_cache_arguments, _run_cache, "show (--info) or empty (--clear) the compile cache")
