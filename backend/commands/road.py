"""`steerlab road`: roads as ASAM OpenDRIVE.

    steerlab road export NAME --xodr FILE [--lane-width 3]   a road of data/roads/ as .xodr
    steerlab road import FILE.xodr [--name NAME] [--out FILE.yaml]   lines, arcs, spirals in

The conversions are `controller.opendrive`'s. Import writes `<roads dir>/<name>.yaml`
(`STEERLAB_ROADS_DIR`, default the shipped `data/roads/`) unless `--out` says where, and
never overwrites a road without `--force`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="road_command", required=True, metavar="ACTION")
    export = sub.add_parser("export", help="write a road as OpenDRIVE (.xodr)")
    export.add_argument("name", help="road name (data/roads/<name>.yaml or the roads dir)")
    export.add_argument("--xodr", type=Path, required=True, help="the .xodr file to write")
    export.add_argument(
        "--lane-width", type=float, default=3.0, help="width of the lane [m] (default 3)"
    )
    imported = sub.add_parser("import", help="read an OpenDRIVE road into steerlab's format")
    imported.add_argument("file", type=Path, help="the .xodr file")
    imported.add_argument("--name", help="road name (default: the OpenDRIVE road's name)")
    imported.add_argument("--road-id", help="which <road> of the file (default: the first)")
    imported.add_argument("--out", type=Path, help="the road YAML to write")
    imported.add_argument("--force", action="store_true", help="overwrite an existing road")
    imported.add_argument(
        "--tolerance", type=float, default=1e-6, help="largest gap between geometries [m, rad]"
    )


def run(args: argparse.Namespace) -> int:
    from backend.core.config import Settings
    from controller import opendrive
    from controller.messages import is_road_name
    from controller.road import ROAD_DIR, Road, load_road

    roads_dir = Settings().roads_dir or ROAD_DIR
    try:
        if args.road_command == "export":
            road = load_road(args.name, roads_dir)
            opendrive.export_xodr(road, args.xodr, lane_width=args.lane_width)
            print(
                f"wrote {args.xodr}: road {road.name!r}, {road.length:.1f} m, "
                f"{road.n_segments} geometries, lane {args.lane_width:g} m"
            )
            return 0
        if not args.file.is_file():
            raise ValueError(f"no file {args.file}")
        result = opendrive.import_xodr(
            args.file, name=args.name, road_id=args.road_id, tolerance=args.tolerance
        )
        name = result.spec.name
        if not is_road_name(name):
            raise ValueError(f"{name!r} is no road name (a-z, 0-9, '_', '-'): give --name")
        target = args.out or Path(roads_dir) / f"{name}.yaml"
        if target.exists() and not args.force:
            raise ValueError(f"{target} exists (use --force to overwrite it)")
        road = Road.from_spec(result.spec)  # checks that steerlab can drive it
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(opendrive.road_spec_yaml(result.spec), encoding="utf-8")
        widths = ", ".join(f"{w:g}" for w in result.lane_widths) or "none given"
        print(
            f"wrote {target}: road {name!r}, {road.length:.1f} m, {road.n_segments} segments; "
            f"driving lane widths in the file: {widths} m (steerlab takes the width per trial)"
        )
        return 0
    except (ValueError, OSError) as error:
        print(f"steerlab road: {error}", file=sys.stderr)
        return 2
