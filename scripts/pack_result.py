"""Keep an evaluation's result.json in git: compact JSON, gzip-compressed (mtime 0, so the same result gives
the same bytes), written atomically. The per-action timings (`seconds`, noise far above 0.1 ms) are rounded
to 0.1 ms, a sixth of a never-stopping row's bytes; everything else, actions included, is kept exactly (the
viewer replays the actions). `clothflat report` and the tests read the .json.gz as they read JSON. The source
may itself be packed (re-packing a packed file changes nothing).

    python scripts/pack_result.py outputs/eval/row/result.json docs/task-v3-results/eval/row.json.gz
"""

import gzip
import json
import os
import sys

SECONDS_DIGITS = 4


def packed_bytes(result: dict) -> bytes:
    """The packed form of one result: its episodes' timings rounded, compact JSON, gzip at mtime 0."""
    episodes = [{**e, "seconds": [round(s, SECONDS_DIGITS) for s in e["seconds"]]} if "seconds" in e else e
                for e in result.get("episodes", [])]
    slim = {**result, "episodes": episodes} if "episodes" in result else result
    return gzip.compress(json.dumps(slim, separators=(",", ":")).encode(), 9, mtime=0)


def main() -> None:
    source, target = sys.argv[1:3]
    with (gzip.open if source.endswith(".gz") else open)(source, "rt") as f:
        packed = packed_bytes(json.load(f))
    with open(target + ".tmp", "wb") as f:
        f.write(packed)
    os.replace(target + ".tmp", target)


if __name__ == "__main__":
    main()
