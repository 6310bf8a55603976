"""One markdown table of escp's figures per benchmark run folder, a row per run (robot, guess, seed).

    python scripts/seed_tables.py OUT_DIR [OUT_DIR ...] [--method escp]

Reads each folder's settings.json and summary.json (written by ``escp-drake bench``), so that the
tables in the README are made from the runs' own summaries, not copied by hand.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def _fmt(x, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if argv else 2
    method = "escp"
    if "--method" in argv:
        i = argv.index("--method")
        method = argv[i + 1]
        argv = argv[:i] + argv[i + 2 :]
    for folder in argv:
        if not (Path(folder) / "summary.json").is_file() or not (Path(folder) / "settings.json").is_file():
            print(
                f"error: {folder!r} has no summary.json and settings.json (a folder escp-drake bench wrote)",
                file=sys.stderr,
            )
            return 2
    if not argv:
        print(__doc__, file=sys.stderr)
        return 2
    print(
        "| robot | guess | seed | success | false successes | manifold error (median) | wall time median / p90 (s) "
        "| fine iterations (mean) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for folder in map(Path, argv):
        settings = json.loads((folder / "settings.json").read_text())
        summary = json.loads((folder / "summary.json").read_text())
        v = summary["methods"].get(method)
        if v is None:
            continue
        guess = settings.get("init") or ("straight" if settings["robot"] == "unicycle" else "roadmap")
        print(
            f"| {settings['robot']} | {guess} | {settings['seed']} | {v['successes']}/{v['trials']} | "
            f"{v.get('false_successes', 0)} | {_fmt(v['manifold_error']['median'], '.1e')} | "
            f"{_fmt(v['solve_time_s']['median'], '.3f')} / {_fmt(v['solve_time_s']['p90'], '.3f')} | "
            f"{_fmt(v['iterations']['mean'], '.1f')} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
