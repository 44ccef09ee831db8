"""experiments/datasets.sh: a missing dataset folder is generated from the recipe its name gives, a version
suffix dropped, and a folder already generated is left alone (`clothflat` replaced by a recorder)."""

import subprocess
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "datasets.sh"


def test_ensure_datasets_names_the_recipe_and_skips_a_generated_folder(tmp_path):
    done = tmp_path / "small"
    (done / "meta").mkdir(parents=True)
    (done / "meta" / "clothflat.json").write_text("{}")
    folders = [tmp_path / "small-half-v2", tmp_path / "siblings-v2.1", tmp_path / "screen-siblings", done]
    script = f'clothflat() {{ echo "$@"; }}; source {SCRIPT}; ensure_datasets {" ".join(map(str, folders))}'
    calls = subprocess.run(["bash", "-c", script], capture_output=True, text=True, check=True).stdout.splitlines()
    assert [c.split()[:3] for c in calls] == [
        ["generate", "small-half", "--out"], ["generate", "siblings", "--out"], ["generate", "screen-siblings", "--out"]]
    assert [c.split()[3] for c in calls] == [str(f) for f in folders[:3]]
