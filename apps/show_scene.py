#!/usr/bin/env python3
"""Samples a tabletop scene and writes it, with the open hand above it, as Meshcat HTML.

    .venv/bin/python apps/show_scene.py --objects duck,cube --seed 3 --html scene.html

The page works offline: open it in any browser. With ``--duration`` the scene is also
simulated and the recording plays back in the page.
"""

import argparse
import sys
from pathlib import Path

from pydrake.all import Meshcat, MeshcatParams, Simulator

from mgdrake.errors import MgdrakeError
from mgdrake.scene import SampleTabletopScene
from mgdrake.station import FixDesiredStatesToDefaults, MakeStation, Scenario


def run(*, objects: list[str], seed: int, html: Path, hand: str, duration: float) -> None:
    """Builds the station for a sampled scene and saves the Meshcat page to ``html``."""
    scene = SampleTabletopScene(objects, seed=seed)
    meshcat = Meshcat(MeshcatParams(host="localhost"))
    meshcat.SetCameraPose(camera_in_world=[0.35, -0.45, 0.40], target_in_world=[0.0, 0.0, 0.08])
    station = MakeStation(Scenario(hand=hand, scene=scene), meshcat=meshcat)
    context = station.CreateDefaultContext()
    FixDesiredStatesToDefaults(station, context)
    if duration > 0:
        meshcat.StartRecording()
        Simulator(station, context).AdvanceTo(duration)
        meshcat.StopRecording()
        meshcat.PublishRecording()
    else:
        station.ForcedPublish(context)
    html.parent.mkdir(parents=True, exist_ok=True)
    html.write_text(meshcat.StaticHtml())
    for obj, name in zip(scene.objects, scene.InstanceNames()):
        print(f"{name}: p_WO = [{', '.join(f'{v:.3f}' for v in obj.translation)}]")
    print(f"wrote {html}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", default="duck,cube",
                        help="comma-separated registry names or mesh paths (default: duck,cube)")
    parser.add_argument("--seed", type=int, default=0, help="placement seed")
    parser.add_argument("--html", type=Path, default=Path("scene.html"), help="output page")
    parser.add_argument("--hand", choices=["floating", "arm"], default="floating",
                        help="floating hand or UR10e-mounted hand")
    parser.add_argument("--duration", type=float, default=0.0,
                        help="seconds to simulate and record (default: a still snapshot)")
    args = parser.parse_args(argv)
    try:
        run(objects=[o for o in args.objects.split(",") if o], seed=args.seed, html=args.html,
            hand=args.hand, duration=args.duration)
    except MgdrakeError as e:
        print(f"show_scene: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
