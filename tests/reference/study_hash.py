"""The checked-in content digest of a small in-silico study, and how to rewrite it.

`python tests/reference/study_hash.py` prints the digest of the reference study (one simulated
participant, the paper's protocol, seed 2018) for the running environment;
`--update` (or `make study-hash`) rewrites `study_digest.json` beside this file. Do that only
on purpose — after a change that alters simulated numbers (the model, a law, a measure, a
locked version) — and say so in CHANGELOG.md; `tests/reference/test_reproducibility.py` fails
until then, naming the files whose numbers changed.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

REFERENCE_FILE = Path(__file__).with_name("study_digest.json")
SETTINGS = {"participants": 1, "seed": 2018, "protocol": "oudshoorn2018", "jobs": 1}
"""The reference study: small enough for the suite, every condition, kind and road width."""


def compute(out_dir: Path) -> dict:
    """Simulate the reference study into ``out_dir``; returns its digest with the settings."""
    from backend.commands.simulate import main as simulate
    from backend.core.environment import environment, study_digest

    simulate(
        SETTINGS["participants"],
        out_dir,
        seed=SETTINGS["seed"],
        protocol=SETTINGS["protocol"],
        jobs=SETTINGS["jobs"],
        progress=False,
    )
    packages = environment()["packages"]
    return {"settings": SETTINGS, "packages": packages, **study_digest(out_dir)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--update", action="store_true", help=f"rewrite {REFERENCE_FILE.name}")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        digest = compute(Path(tmp))
    text = json.dumps(digest, indent=2, sort_keys=True) + "\n"
    if args.update:
        REFERENCE_FILE.write_text(text, encoding="utf-8")
        print(f"wrote {REFERENCE_FILE}: study {digest['study']}")
    else:
        print(text, end="")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    raise SystemExit(main())
