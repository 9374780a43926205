"""``python -m ego_lightning.stages list|prune [--store DIR] [--dry-run]`` — what the stage store holds.

``list`` prints one line per entry: stage, key, when it finished, its run dir, whether its checkpoint still
exists, and why it can no longer be used (an older record format, a checkpoint gone, a data version that is not
the current one). ``prune`` removes those entries (and the run dirs the store itself trained). The store is
``paths.stage_store`` (default ``<PROJECT_ROOT or cwd>/outputs/stages``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from ego_lightning.utils import stages as store


def current_version(kind: str) -> str | None:
    """The current generator version of a synthetic data kind (None for a kind this checkout does not make)."""
    from ego_lightning.data.synthetic import KINDS, kind_version

    return kind_version(kind) if kind in KINDS else None


def _default_store() -> Path:
    return Path(os.environ.get("PROJECT_ROOT") or Path.cwd()) / "outputs" / "stages"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ego_lightning.stages", description=__doc__.split("\n\n")[0])
    ap.add_argument("command", choices=("list", "prune"))
    ap.add_argument("--store", type=Path, default=None, help="the stage store folder (default: outputs/stages)")
    ap.add_argument("--dry-run", action="store_true", help="prune: only say what would be removed")
    args = ap.parse_args(argv)
    root = args.store or _default_store()
    if not root.is_dir():
        print(f"error: {root}: no stage store there (pass --store DIR)", file=sys.stderr)
        return 2

    if args.command == "list":
        recs = store.entries(root)
        print(f"{'stage':<16}{'key':<18}{'finished':<18}{'ckpt':<6}{'run dir':<60} status")
        for r in recs:
            when = time.strftime("%Y-%m-%d %H:%M", time.localtime(r["finished"])) if r.get("finished") else "-"
            reason = store.stale_reason(r, current_version)
            print(f"{r.get('stage', '?'):<16}{r.get('key', '?'):<18}{when:<18}{'yes' if r['ckpt_exists'] else 'NO':<6}"
                  f"{r.get('run_dir', '-'):<60} {reason or 'ok'}")
        print(f"{len(recs)} entries in {root}")
        return 0
    removed = store.prune(root, current_version, dry_run=args.dry_run)
    for r in removed:
        print(f"{'would remove' if args.dry_run else 'removed'} {r.get('stage')}/{r.get('key')}: {r['reason']}")
    print(f"{len(removed)} {'stale entries' if args.dry_run else 'entries removed'} in {root}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
