"""``omnictrl cache``: the compiled-code cache."""

from __future__ import annotations

import argparse
import time

from ..errors import ConfigError


def _size(text: str) -> int:
    """'500M', '2G', '1048576' -> bytes."""
    t = text.strip().upper().removesuffix("B")
    mult = {"K": 1 << 10, "M": 1 << 20, "G": 1 << 30}.get(t[-1:], 1)
    try:
        v = float(t[:-1] if t[-1:] in "KMG" else t)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a size such as 500M, 2G or a number of bytes") from None
    if not v >= 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a non-negative size")
    return int(v * mult)


def cmd_cache(args: argparse.Namespace) -> int:
    from .. import codegen

    root = codegen.cache_dir(create=False)
    if args.max_size is not None and args.action != "prune":
        raise ConfigError.field("--max-size", args.max_size, "given only with `omnictrl cache prune`")
    if args.action == "clear":
        freed = codegen.clear_cache()
        print(f"cleared {root}: {freed / 2**20:.1f} MiB freed")
        return 0
    if args.action == "prune":
        gone = codegen.prune_cache(codegen.DEFAULT_MAX_BYTES if args.max_size is None else args.max_size)
        left = sum(e.size for e in codegen.cache_entries())
        print(f"pruned {len(gone)} entries ({sum(e.size for e in gone) / 2**20:.1f} MiB); {left / 2**20:.1f} MiB left in {root}")
        return 0
    entries = codegen.cache_entries()
    if args.action == "info":
        total = sum(e.size for e in entries)
        print(f"cache folder   {root}{'' if root.exists() else ' (not created yet)'}")
        print("               ($OMNICTRL_CACHE, else ~/.cache/omnictrl; mode 0700, verified before loading)")
        print(f"entries        {len(entries)} ({sum(not e.valid for e in entries)} invalid, rebuilt on next use)")
        print(f"size           {total / 2**20:.1f} MiB (pruned to {codegen.DEFAULT_MAX_BYTES / 2**30:.0f} GiB after each build)")
        cc, why = codegen.find_compiler()
        stray = codegen.stray_items()
        print(f"compiler       {' '.join(cc) if cc else why}")
        if stray:
            print(f"other items    {len(stray)} (older versions' files, links, killed builds; never loaded; `cache clear` removes them)")
        return 0
    if not entries:
        print(f"no compiled entries in {root}")
        return 0
    now = time.time()
    print(f"{'name':28s} {'kind':8s} {'size':>9s} {'built':>8s} {'used':>8s} {'build':>7s}  flags   status")
    for e in sorted(entries, key=lambda e: -e.last_used):
        age = lambda t: "?" if t <= 0 else f"{(now - t) / 3600:.1f} h" if now - t < 172800 else f"{(now - t) / 86400:.0f} d"  # noqa: E731
        status = "ok" if e.valid else f"invalid: {e.problem}"
        print(f"{e.name[:28]:28s} {e.kind:8s} {e.size / 2**20:7.1f} M {age(e.built):>8s} {age(e.last_used):>8s} {e.build_seconds:6.1f}s  {' '.join(e.flags):7s} {status}")
    return 0


def add_cache_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl cache``: the compiled-code cache."""
    p = sub.add_parser("cache", help="the compiled-code cache: list, info, clear, prune --max-size")
    p.add_argument("action", choices=("list", "info", "clear", "prune"), help="what to do", nargs="?", default="list")
    p.add_argument("--max-size", type=_size, default=None, help="prune: keep at most this much (e.g. 500M, 2G; default 1G)")
    p.set_defaults(func=cmd_cache)
