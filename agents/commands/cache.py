"""`magarro cache clean [--max-age DAYS] [--max-size MB] | show`: the cache folder.

References, unpacked scenes, benchmark results and run folders (`magarro.render.cache`):
`clean` removes the least recently used entries, `show` says how much the folder holds.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

DEFAULT_MAX_AGE_DAYS = 14.0


def register(subparsers) -> None:
    cache = subparsers.add_parser("cache", help="the cache folder (references, unpacked scenes)")
    actions = cache.add_subparsers(dest="action", required=True)
    clean = actions.add_parser("clean", help="remove the least recently used entries")
    clean.add_argument("--max-age", type=float, metavar="DAYS",
                       help=f"remove entries unused for this long (default {DEFAULT_MAX_AGE_DAYS:g}"
                            " days unless --max-size is given; 0 removes everything)")
    clean.add_argument("--max-size", type=float, metavar="MB",
                       help="then remove the least recently used until the rest fits")
    clean.add_argument("--cache-dir", type=Path, help="the cache folder (default: MAGARRO_CACHE_DIR)")
    clean.add_argument("--dry-run", action="store_true", help="list what would be removed")
    clean.set_defaults(run=run_cache_clean)
    show = actions.add_parser("show", help="the cache folder and its size")
    show.add_argument("--cache-dir", type=Path)
    show.set_defaults(run=run_cache_show)


def run_cache_clean(args: argparse.Namespace) -> int:
    from magarro.render.cache import cache_root, clean

    for name in ("max_age", "max_size"):
        value = getattr(args, name)
        if value is not None and not value >= 0:
            print(f"magarro cache clean: --{name.replace('_', '-')} must be >= 0, got {value}",
                  file=sys.stderr)
            return 2
    max_age = args.max_age if args.max_age is not None else (
        None if args.max_size is not None else DEFAULT_MAX_AGE_DAYS)
    removed, kept = clean(max_age_s=None if max_age is None else max_age * 86400.0,
                          max_bytes=None if args.max_size is None else int(args.max_size * 1e6),
                          cache_dir=args.cache_dir, dry_run=args.dry_run)
    verb = "would remove" if args.dry_run else "removed"
    for entry in removed:
        print(f"{verb} {entry.path} ({entry.bytes / 1e6:.1f} MB)")
    freed = sum(e.bytes for e in removed)
    print(f"{cache_root(args.cache_dir)}: {verb} {len(removed)} entries ({freed / 1e6:.1f} MB), "
          f"{kept / 1e6:.1f} MB kept")
    return 0


def run_cache_show(args: argparse.Namespace) -> int:
    from magarro.render.cache import cache_root, entries

    found = entries(args.cache_dir)
    print(f"{cache_root(args.cache_dir)}: {len(found)} entries, "
          f"{sum(e.bytes for e in found) / 1e6:.1f} MB")
    return 0
