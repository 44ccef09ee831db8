"""scripts/pack_result.py: timings rounded to 0.1 ms, everything else (actions, NC) kept exactly, the same
result packed twice (or re-packed from its packed file) gives the same bytes."""

import gzip
import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "pack_result.py"


def test_packing_rounds_only_the_timings_and_is_stable(tmp_path):
    result = {"label": "r", "config": {"seed": 0}, "summary": {"all": {"s_per_action_mean": 0.123456789}},
              "episodes": [{"nc": [0.1234567890123, 0.5], "actions": [[0.30000001192092896, -0.1, 0.2, 0.7]],
                            "seconds": [0.123456789], "stop": None}]}
    source = tmp_path / "result.json"
    source.write_text(json.dumps(result))
    first, again = tmp_path / "a.json.gz", tmp_path / "b.json.gz"
    subprocess.run([sys.executable, str(SCRIPT), str(source), str(first)], check=True)
    subprocess.run([sys.executable, str(SCRIPT), str(first), str(again)], check=True)
    packed = json.loads(gzip.decompress(first.read_bytes()))
    assert packed["episodes"][0]["seconds"] == [0.1235]
    assert packed["episodes"][0]["actions"] == result["episodes"][0]["actions"]
    assert packed["episodes"][0]["nc"] == result["episodes"][0]["nc"] and packed["summary"] == result["summary"]
    assert first.read_bytes() == again.read_bytes()
