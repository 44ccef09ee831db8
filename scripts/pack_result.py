"""Keep an evaluation's result.json in git: compact JSON, gzip-compressed (mtime 0, so the same result gives
the same bytes), written atomically. `clothflat report` and the tests read the .json.gz as they read JSON.

    python scripts/pack_result.py outputs/eval/row/result.json docs/task-v3-results/eval/row.json.gz
"""

import gzip
import json
import os
import sys


def main() -> None:
    source, target = sys.argv[1:3]
    with open(source) as f:
        packed = gzip.compress(json.dumps(json.load(f), separators=(",", ":")).encode(), 9, mtime=0)
    with open(target + ".tmp", "wb") as f:
        f.write(packed)
    os.replace(target + ".tmp", target)


if __name__ == "__main__":
    main()
