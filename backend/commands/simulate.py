"""`steerlab simulate --participants N --out DIR [--seed S]`: the whole study in silico.

Runs the protocol (default the paper's, ``oudshoorn2018``) for N simulated participants
"P01".."PNN": participant k gets the counterbalanced sequence the protocol's assignment
rule gives (``protocols.counterbalance.assign_sequence``: k mod 12 for the paper), and a
driver drawn from the cohort distributions of ``controller.driver`` with the seed. Each
trial's drive (``Protocol.drive``: its condition's law and parameters, lane width, road,
speed) is the value the rig would be sent. Every trial of every participant is stepped at
1 kHz, all together (vectorised across trials, split over ``--jobs`` processes), with the
guidance computed by the same function the real-time controller calls. Writes into DIR:

- ``telemetry/<participant>_<drive>_<condition>_<kind>_<width>m.parquet``: 100 Hz
  telemetry with the trial metadata inside (``controller.telemetry_io``);
- ``trials.csv``: one row per trial (participant, condition, lane_width, kind, file, law,
  block, sequence, trial_index, position_in_block, seed); sequences, blocks, drives and
  positions are numbered from 1, as in the server's exports and on the console;
- ``drivers.csv``: the simulated driver of every trial (participant, file and parameters:
  a participant's driver varies from drive to drive and practises);
- ``measures.csv``: the measures table (``backend.analysis.measures.measures_table`` over
  10 s - 150 s, TLC capped at ``--tlc-cap`` s, both recorded in every row); each worker
  measures the tables it writes, so the files are not read again (the same numbers);
- ``simulation.json``: the settings of the run and the software environment;
- ``environment.json``: the software environment alone (``backend.core.environment``);
- ``comparison.md``: Table 1 of the run (3 m road, test drives) side by side with the
  paper's — each cell's mean and between-participant SD, the paper-method F and pairwise
  pattern, the cells that are off marked (``backend.analysis.calibration``); also printed;
- ``study_digest.json``: content hashes of every telemetry file and of ``measures.csv``
  (``backend.core.environment.study_digest``), to compare runs across machines.

The same arguments give byte-identical files, whatever ``--jobs`` is, on the same commit
(the telemetry metadata records the commit); the digests are the same on any commit that
computes the same numbers.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--participants", type=int, required=True, help="number of participants")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--seed", type=int, default=2018, help="seed of drivers and noise")
    parser.add_argument("--protocol", default="oudshoorn2018", help="protocol name or YAML path")
    parser.add_argument("--road", default=None, help="road name (default: protocol's)")
    parser.add_argument("--dt", type=float, default=0.001, help="integration step [s]")
    parser.add_argument(
        "--jobs", type=int, default=None, help="worker processes (default: up to 2)"
    )
    parser.add_argument("--tlc-cap", type=float, default=20.0, help="cap of infinite TLC [s]")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


@dataclass(frozen=True)
class SimulatedTrial:
    """One trial of the in-silico study: where it sits in the protocol (0-based, as the
    protocol counts; the files number from 1, `numbered`) and what to run."""

    participant: str
    sequence: int
    trial_index: int
    block: int
    position_in_block: int
    file: str
    spec: object
    """The ``controller.simulation.TrialSpec``."""


def numbered(item: SimulatedTrial) -> dict[str, int]:
    """Where a trial sits, numbered from 1 as in every file a researcher reads."""
    return {
        "block": item.block + 1,
        "sequence": item.sequence + 1,
        "trial_index": item.trial_index + 1,
        "position_in_block": item.position_in_block + 1,
    }


def participant_code(k: int, n: int) -> str:
    """Pseudonymous code of the k-th (0-based) of n participants: P01, P02, ..."""
    return f"P{k + 1:0{max(2, len(str(n)))}d}"


def trial_seed(seed: int, participant_index: int, trial_index: int) -> int:
    """The noise seed of one trial, derived from the study seed (a 32-bit integer)."""
    import numpy as np

    sequence = np.random.SeedSequence([int(seed), participant_index, trial_index])
    return int(sequence.generate_state(1)[0])


def plan_study(
    n_participants: int, seed: int, protocol, road_name: str | None = None, cohort=None
) -> list[SimulatedTrial]:
    """Every trial of the study, participant by participant, in running order (``road_name``
    replaces the protocol's road). Participant k is a driver of ``cohort`` (default: the
    calibration file's, ``controller.driver.load_cohort``) and in each drive that driver
    after as many drives as it has done before (``controller.driver.driver_for_drive``)."""
    import dataclasses

    from controller.driver import draw_cohort, driver_for_drive, load_cohort
    from controller.simulation import TrialSpec
    from protocols.counterbalance import assign_sequence

    if n_participants < 1:
        raise ValueError(f"--participants must be at least 1, got {n_participants}")
    cohort = cohort if cohort is not None else load_cohort()
    drivers = draw_cohort(n_participants, seed, cohort)
    counts = [0] * len(protocol.sequences)
    plan = []
    for k in range(n_participants):
        sequence = assign_sequence(counts)
        counts[sequence] += 1
        code = participant_code(k, n_participants)
        for trial in protocol.schedule(sequence):
            noise_seed = trial_seed(seed, k, trial.index)
            drive = protocol.drive(trial.condition, trial.kind, trial.lane_width, seed=noise_seed)
            if road_name is not None:
                drive = dataclasses.replace(drive, road=road_name)
            driver = driver_for_drive(drivers[k], trial.index, noise_seed, cohort)
            spec = TrialSpec(
                participant=code, drive=drive, condition=trial.condition, driver=driver
            )
            drive_number = trial.index + 1
            name = f"{code}_{drive_number:02d}_{trial.condition}_{trial.kind}_{trial.lane_width:g}m"
            plan.append(
                SimulatedTrial(
                    participant=code,
                    sequence=sequence,
                    trial_index=trial.index,
                    block=trial.block,
                    position_in_block=trial.position_in_block,
                    file=f"{name}.parquet",
                    spec=spec,
                )
            )
    return plan


def _metadata(item: SimulatedTrial, protocol_name: str, dt: float, version: str) -> dict:
    from backend.core.environment import environment

    spec = item.spec
    drive = spec.drive
    return {
        "participant": spec.participant,
        "condition": spec.condition,
        "law": drive.law,
        "lane_width": drive.lane_width,
        "kind": drive.kind,
        "protocol": protocol_name,
        "seed": drive.seed,
        "vehicle_width": None,  # filled by the worker from the model
        "software_version": version,
        "environment": environment(),
        "source": "simulation",
        "road": drive.road,
        "drive": drive.to_dict(),
        "dt": dt,
        **{k: v for k, v in numbered(item).items() if k != "position_in_block"},
        "driver": spec.driver_params.to_dict(),
    }


def _run_group(
    items, telemetry_dir, protocol_name, dt, version, measuring, report
) -> dict[str, tuple[str, dict]]:
    """Simulate a group of trials together and write their files; returns each file's
    `telemetry_digest` and its measures with the ``measuring`` settings
    (``backend.analysis.measures.table_measures``), both taken here, in the worker, from the
    table it writes (reading the file back gives the same table)."""
    from backend.analysis.measures import table_measures
    from backend.core.environment import table_digest
    from controller.road import load_road
    from controller.simulation import ModelParams, simulate_batch
    from controller.telemetry_io import telemetry_table, write_telemetry_table

    if not items:
        return {}
    model = ModelParams()
    road = load_road(items[0].spec.drive.road)
    frames = simulate_batch([it.spec for it in items], road, dt, report, model=model)
    taken = {}
    for item, frame in zip(items, frames, strict=True):
        metadata = _metadata(item, protocol_name, dt, version)
        metadata["vehicle_width"] = model.vehicle.front_track
        metadata["duration"] = float(frame["t"].iloc[-1]) if len(frame) else 0.0
        table = telemetry_table(frame, metadata)
        write_telemetry_table(Path(telemetry_dir) / item.file, table)
        taken[item.file] = (table_digest(table), table_measures(table, measuring))
    return taken


def _worker(job, items, telemetry_dir, protocol_name, dt, version, measuring, queue) -> None:
    import traceback

    reported = [0.0]

    def report(fraction: float) -> None:
        # Every 0.5 % (about 200 a worker, not one per simulated second): the parent's
        # bar updates take the CPU the workers simulate on.
        if fraction - reported[0] >= 0.005 or fraction >= 1.0:
            reported[0] = fraction
            queue.put(("progress", job, fraction))

    try:
        taken = _run_group(items, telemetry_dir, protocol_name, dt, version, measuring, report)
        queue.put(("done", job, taken))
    except BaseException:  # the parent reports it and stops
        queue.put(("error", job, traceback.format_exc()))


def _simulate_all(
    plan, telemetry_dir, protocol_name, dt, version, measuring, jobs, show_progress
) -> dict[str, tuple[str, dict]]:
    """Simulate the plan on ``jobs`` processes; returns every file's telemetry digest and
    measures (`_run_group`)."""
    from tqdm import tqdm

    n = len(plan)
    bar = tqdm(
        total=n,
        unit="trial",
        desc="simulating",
        disable=not show_progress,
        bar_format="{l_bar}{bar}| {n:.1f}/{total} trials [{elapsed}<{remaining}]",
    )
    groups = [plan[j::jobs] for j in range(jobs)]
    groups = [g for g in groups if g]
    try:
        if len(groups) == 1:

            def report(fraction: float) -> None:
                bar.update(fraction * n - bar.n)

            taken = _run_group(
                groups[0], telemetry_dir, protocol_name, dt, version, measuring, report
            )
            bar.update(n - bar.n)
            return taken
        import multiprocessing
        import queue as queue_module

        context = multiprocessing.get_context("fork")
        queue = context.Queue()
        workers = [
            context.Process(
                target=_worker,
                args=(j, group, telemetry_dir, protocol_name, dt, version, measuring, queue),
                daemon=True,
            )
            for j, group in enumerate(groups)
        ]
        for worker in workers:
            worker.start()
        done_fraction = [0.0] * len(groups)
        taken: dict[str, tuple[str, dict]] = {}
        finished = 0
        try:
            while finished < len(groups):
                try:
                    kind, job, value = queue.get(timeout=1.0)
                except queue_module.Empty:
                    dead = [w for w in workers if not w.is_alive() and w.exitcode not in (0,)]
                    if dead:
                        raise RuntimeError("a simulation worker died") from None
                    continue
                if kind == "progress":
                    done_fraction[job] = value
                elif kind == "done":
                    done_fraction[job] = 1.0
                    taken.update(value)
                    finished += 1
                else:
                    raise RuntimeError(f"simulation worker {job} failed:\n{value}")
                total = sum(f * len(g) for f, g in zip(done_fraction, groups, strict=True))
                bar.update(total - bar.n)
        finally:
            for worker in workers:
                if worker.is_alive():
                    worker.terminate()
                worker.join()
        return taken
    finally:
        bar.close()


def main(
    n_participants: int,
    out_dir: Path,
    *,
    seed: int = 2018,
    protocol: str = "oudshoorn2018",
    road: str | None = None,
    dt: float = 0.001,
    jobs: int | None = None,
    tlc_cap: float = 20.0,
    progress: bool = True,
) -> dict:
    """Run the in-silico study; returns {"trials": DataFrame, "measures": DataFrame}."""
    import json
    import os

    import pandas as pd

    from backend.analysis.calibration import comparison_markdown, table1_comparison
    from backend.analysis.measures import measure_settings, measures_table
    from backend.core.environment import environment, study_digest, write_environment
    from backend.core.version import software_version
    from controller.driver import load_cohort
    from protocols import load_protocol

    if not (math.isfinite(dt) and 0.0 < dt <= 0.01):
        raise ValueError(f"--dt must be in (0, 0.01] s, got {dt}")
    if seed < 0:
        raise ValueError(f"--seed must be >= 0, got {seed}")
    study = load_protocol(protocol)
    road_name = road or study.trial.road
    plan = plan_study(n_participants, seed, study, road)
    jobs = jobs if jobs is not None else min(2, os.cpu_count() or 1)
    if jobs < 1:
        raise ValueError(f"--jobs must be at least 1, got {jobs}")
    out_dir = Path(out_dir)
    telemetry_dir = out_dir / "telemetry"
    telemetry_dir.mkdir(parents=True, exist_ok=True)
    version = software_version()

    window = (10.0, 150.0)
    measuring = measure_settings(window=window, tlc_cap=tlc_cap)
    taken = _simulate_all(plan, telemetry_dir, study.name, dt, version, measuring, jobs, progress)

    trials = pd.DataFrame(
        {
            "participant": [it.participant for it in plan],
            "condition": [it.spec.condition for it in plan],
            "lane_width": [it.spec.drive.lane_width for it in plan],
            "kind": [it.spec.drive.kind for it in plan],
            "file": [it.file for it in plan],
            "law": [it.spec.drive.law for it in plan],
            **pd.DataFrame([numbered(it) for it in plan]).to_dict("list"),
            "seed": [it.spec.drive.seed for it in plan],
        }
    )
    trials.to_csv(out_dir / "trials.csv", index=False)
    drivers = pd.DataFrame(
        [
            {"participant": it.participant, "file": it.file, **it.spec.driver_params.to_dict()}
            for it in plan
        ]
    )
    drivers.to_csv(out_dir / "drivers.csv", index=False)
    measures = measures_table(
        trials,
        telemetry_dir=telemetry_dir,
        window=window,
        tlc_cap=tlc_cap,
        use_cache=False,
        measured={file: measures for file, (_, measures) in taken.items()},
    )
    measures.to_csv(out_dir / "measures.csv", index=False)
    settings = {
        "participants": n_participants,
        "seed": seed,
        "protocol": study.name,
        "road": road_name,
        "speed": study.trial.speed,
        "dt": dt,
        "window": list(window),
        "tlc_cap": tlc_cap,
        "software_version": version,
        "environment": environment(),
        "trials": len(plan),
        "driver_model": load_cohort().model_version,
        "cohort": Path(load_cohort().source).name,
    }
    (out_dir / "simulation.json").write_text(json.dumps(settings, indent=2, sort_keys=True) + "\n")
    comparison = comparison_markdown(
        *table1_comparison(measures),
        title=f"steerlab simulate: {n_participants} participants, seed {seed}, against the paper",
    )
    (out_dir / "comparison.md").write_text(comparison)
    write_environment(out_dir)
    (out_dir / "study_digest.json").write_text(
        json.dumps(
            study_digest(out_dir, {f: d for f, (d, _) in taken.items()}), indent=2, sort_keys=True
        )
        + "\n"
    )
    return {"trials": trials, "measures": measures, "comparison": comparison}


def run(args: argparse.Namespace) -> int:
    result = main(
        args.participants,
        args.out,
        seed=args.seed,
        protocol=args.protocol,
        road=args.road,
        dt=args.dt,
        jobs=args.jobs,
        tlc_cap=args.tlc_cap,
        progress=not args.no_progress,
    )
    print(result["comparison"])
    print(f"wrote {len(result['trials'])} trials to {args.out}")
    return 0
