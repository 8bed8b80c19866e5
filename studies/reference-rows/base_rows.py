"""Write regimes-mujoco's expert, bc, bc-h, dart and dagger rows from the suite's last resume file
(commit 52bc49f) to resume/regimes-mujoco-base.rows.jsonl, labelled regimes-mujoco-base, for
`results migrate` (README, Decision). The rows predate row hashing: import them with
`alice-il results --import FILE --allow-unverified`; their integrity is git's.

    python studies/reference-rows/base_rows.py
"""

import json
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
KEEP = {"expert", "bc", "bc-h", "dart", "dagger"}


def main() -> None:
    text = subprocess.run(["git", "show", "52bc49f:resume/regimes-mujoco.rows.jsonl"], cwd=ROOT, check=True,
                          capture_output=True, text=True).stdout
    entries = [json.loads(line) for line in text.splitlines() if line.strip()]
    out = [json.dumps({**e, "suites": ["regimes-mujoco-base"]}) + "\n" for e in entries if e["row"]["algo"] in KEEP]
    target = ROOT / "resume" / "regimes-mujoco-base.rows.jsonl"
    target.write_text("".join(out))
    print(f"wrote {len(out)} rows to {target}")


if __name__ == "__main__":
    main()
