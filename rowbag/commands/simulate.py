"""``rowbag simulate``: a synthetic vineyard field log (MCAP) plus its ground truth (*.truth.json)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rowbag.commands.options import ConfigOption
from rowbag.config import load_config
from rowbag.errors import InputError


def register(app: typer.Typer) -> None:
    @app.command("simulate")
    def simulate_cmd(
        out: Path = typer.Option(..., "--out", "-o", help="Output MCAP; the truth goes to OUT.truth.json beside it."),
        world: str = typer.Option("straight", "--world", "-w", help="Vineyard: straight | curved | pergola | riseholme."),
        vines: Optional[Path] = typer.Option(None, "--vines", help="CSV of surveyed vines (Vine ID, Latitude, Longitude, Vine Row); implies --world riseholme."),
        sensor: str = typer.Option("d435", "--sensor", "-s", help="Sensor: d435 | d455 (RGB-D camera) | vlp16 (3-D LIDAR)."),
        driver: str = typer.Option("scripted", "--driver", "-d", help="Driver: scripted (pure pursuit on the true lane) | rowbag (closed loop)."),
        rover: str = typer.Option("jackal", "--rover", help="Rover: jackal | husky."),
        duration: float = typer.Option(30.0, "--duration", help="Simulated seconds."),
        seed: int = typer.Option(0, "--seed", help="Seed of the world and every noise source."),
        lane: Optional[int] = typer.Option(None, "--lane", help="Driven lane index (default: the middle lane)."),
        targets: int = typer.Option(1, "--targets", help="Orange fruit boxes beside the driven lane."),
        decoys: int = typer.Option(0, "--decoys", help="Blue fruit boxes (not targets)."),
        obstacles: int = typer.Option(0, "--obstacles", help="Obstacles on the lane centre (box, person, ...)."),
        offset: float = typer.Option(0.0, "--offset", help="Scripted driver's lateral offset from the lane centre (m, + left)."),
        image_mode: str = typer.Option("both", "--image-mode", help="Camera output: cloud | images | both."),
        decimation: int = typer.Option(4, "--decimation", help="RealSense decimation filter on the 640x360 stream."),
        cloud_stride: int = typer.Option(1, "--cloud-stride", help="Extra pixel stride of the camera point cloud."),
        rate: Optional[float] = typer.Option(None, "--rate", help="Main sensor rate in Hz (default: sim.camera_rate / sim.lidar_rate)."),
        compressed: bool = typer.Option(False, "--compressed", help="Colour images as JPEG CompressedImage."),
        config: ConfigOption = None,
        quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    ) -> None:
        """Simulate a rover in a vineyard and write a field log with standard ROS 2 messages."""
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        from rowbag.replay import FrameBoundaryInterrupts
        from rowbag.sim.simulate import SimOptions, simulate, world_for

        cfg = load_config(config)
        opts = SimOptions(
            world="riseholme" if vines is not None else world, vines=vines, sensor=sensor, driver=driver, rover=rover,
            duration=duration, seed=seed, lane=lane, targets=targets, decoys=decoys, obstacles=obstacles, offset=offset,
            image_mode=image_mode, decimation=decimation, cloud_stride=cloud_stride, sensor_rate=rate, compressed=compressed,
        )
        opts.validate()
        if out.suffix != ".mcap":
            raise InputError(f"--out must end in .mcap, got {out}")
        if not out.parent.is_dir():
            raise InputError(f"output directory does not exist: {out.parent}")
        world_model = world_for(opts, cfg)
        console = Console(stderr=True)
        with FrameBoundaryInterrupts() as interrupts, \
                Progress(TextColumn("simulating"), BarColumn(), TextColumn("{task.completed:.1f}/{task.total:.0f} s"),
                         TimeElapsedColumn(), console=console, disable=quiet) as bar:
            task = bar.add_task("sim", total=duration)

            def progress(t: float) -> None:  # Ctrl-C stops between two simulated steps (not inside a solve)
                bar.update(task, completed=t)
                interrupts.check()

            result = simulate(opts, cfg, out, progress=progress, world=world_model)
        total = sum(result.messages.values())
        console.print(f"wrote {result.mcap} ({total} messages, {result.mcap.stat().st_size / 1e6:.1f} MB) and {result.truth}; "
                      f"collisions {result.collisions}, GPS degraded {100 * result.gps_degraded_fraction:.0f} %")
