"""Reproducibility: the small in-silico study gives the checked-in content digest in the locked
environment, and every result of it records the environment it was made in.

A change that alters any simulated number — telemetry values, trial metadata or a measure —
shows up here in review. When the change is on purpose, rewrite the reference with
`make study-hash` and add a line to CHANGELOG.md.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from study_hash import REFERENCE_FILE, compute

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def reference_study(tmp_path_factory):
    folder = tmp_path_factory.mktemp("reference") / "study"
    return folder, compute(folder)


def test_reference_study_reproduces_the_checked_in_digest(reference_study) -> None:
    reference = json.loads(REFERENCE_FILE.read_text(encoding="utf-8"))
    _, digest = reference_study
    if reference["packages"] != digest["packages"]:
        pytest.fail(
            "the reference digest was made with other package versions than the lock installs "
            f"({reference['packages']} vs {digest['packages']}); run `make test` (it installs "
            "requirements.lock), or after `make lock-upgrade` rewrite it with `make study-hash`"
        )
    changed = sorted(
        name
        for name in set(reference["files"]) | set(digest["files"])
        if reference["files"].get(name) != digest["files"].get(name)
    )
    assert not changed, (
        f"the reference study's numbers changed in {len(changed)} file(s): {changed[:6]} ... "
        "If that is on purpose, run `make study-hash` and add a line to CHANGELOG.md."
    )
    assert digest["study"] == reference["study"]


def test_digest_ignores_the_environment_record(reference_study, tmp_path) -> None:
    """The same numbers give the same digest whatever commit or machine recorded them."""
    import shutil

    import pyarrow.parquet as pq

    from backend.core.environment import telemetry_digest
    from controller.telemetry_io import METADATA_KEY

    study, _ = reference_study
    path = tmp_path / "trial.parquet"
    shutil.copy(sorted((study / "telemetry").glob("*.parquet"))[0], path)
    before = telemetry_digest(path)
    table = pq.read_table(path)
    metadata = json.loads(table.schema.metadata[METADATA_KEY])
    metadata["environment"] = {**metadata["environment"], "git_commit": "0" * 40}
    edited = table.replace_schema_metadata({METADATA_KEY: json.dumps(metadata).encode()})
    pq.write_table(edited, path)
    assert telemetry_digest(path) == before
    metadata["lane_width"] = 4.0  # a recorded trial fact is part of the result
    edited = table.replace_schema_metadata({METADATA_KEY: json.dumps(metadata).encode()})
    pq.write_table(edited, path)
    assert telemetry_digest(path) != before


def test_simulate_records_the_environment_everywhere(reference_study, tmp_path) -> None:
    """simulation.json, environment.json and each telemetry file carry the environment."""
    import pyarrow.parquet as pq

    from backend.core.environment import environment, recorded_environment
    from controller.telemetry_io import METADATA_KEY

    out, _ = reference_study
    env = environment()
    assert json.loads((out / "simulation.json").read_text())["environment"] == env
    assert recorded_environment(out) == env
    digest = json.loads((out / "study_digest.json").read_text())
    assert "measures.csv" in digest["files"] and len(digest["study"]) == 64
    first = sorted((out / "telemetry").glob("*.parquet"))[0]
    metadata = json.loads(pq.read_schema(first).metadata[METADATA_KEY])
    assert metadata["environment"] == env

    # `steerlab analyze` warns before any number when the recording's software differs.
    recorded = {**env, "packages": {**env["packages"], "statsmodels": "0.13.0"}}
    bundle = tmp_path / "bundle"
    bundle.mkdir()
    # Three participants for the statistics: the simulated one and two scaled copies.
    one = pd.read_csv(out / "measures.csv")
    numbers = one.select_dtypes("number").columns.drop("lane_width")
    copies = []
    for k, factor in enumerate((1.0, 1.1, 0.9)):
        copy = one.assign(participant=f"P0{k + 1}")
        copy[numbers] = copy[numbers] * factor
        copies.append(copy)
    pd.concat(copies).to_csv(bundle / "measures.csv", index=False)
    (bundle / "environment.json").write_text(json.dumps(recorded))
    result = subprocess.run(
        [sys.executable, "-m", "backend.cli", "analyze", "--measures", str(bundle / "measures.csv"),
         "--out", str(tmp_path / "stats"), "--no-figures"],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    warning = result.stdout.find("WARNING")
    assert warning >= 0 and "statsmodels 0.13.0 (recorded)" in result.stdout
    assert warning < result.stdout.find("omnibus tests")
    settings = json.loads((tmp_path / "stats" / "analysis_settings.json").read_text())
    assert settings["environment"] == env
    assert settings["recorded_environment_differences"]
