"""``uwfuse simulate``: render a synthetic under-ice dive with ground truth."""

from __future__ import annotations

import click

from uwfuse.cli.options import (
    FiniteFloat,
    config_option,
    overwrite_option,
    show_progress,
    verbosity_options,
    workers_option,
)

#: the largest camera image simulate renders, pixels (16 Mpx; 4K is 8.3 Mpx)
MAX_CAMERA_PIXELS = 16_000_000


def _parse_size(ctx, param, value: str | None):
    if value is None:
        return None
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(
            "expected WIDTHxHEIGHT, e.g. 640x480", param_hint="--camera-size"
        ) from None
    if w < 16 or h < 16:
        raise click.BadParameter("width and height must be ≥ 16 px", param_hint="--camera-size")
    if w * h > MAX_CAMERA_PIXELS:
        raise click.BadParameter(
            f"{w}x{h} is {w * h / 1e6:.0f} Mpx; at most {MAX_CAMERA_PIXELS / 1e6:.0f} Mpx",
            param_hint="--camera-size",
        )
    return w, h


def _camera_overrides(size, fps, mount) -> dict:
    """The ``[sim.camera]`` keys the options set."""
    cam: dict = {}
    if size is not None:
        cam.update(width=size[0], height=size[1])
    if fps is not None:
        cam["fps"] = fps
    if mount is not None:
        cam["mount"] = mount
    return cam


@click.command(name="simulate")
@click.argument("out", type=click.Path(file_okay=False, path_type=str))
@click.option(
    "--duration",
    type=FiniteFloat(min=0, min_open=True, max=86400),
    default=None,
    help="Mission length, s (at most a day).  [default: 60]",
)
@click.option(
    "--scenario",
    type=click.Choice(["nominal", "dropouts", "featureless", "turns", "dvl_outages"]),
    default=None,
    help="What happens in the dive.  [default: nominal]",
)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["mcap", "folder", "both"]),
    default="both",
    show_default=True,
    help="OUT/mission.mcap, the folder layout in OUT, or both.",
)
@click.option(
    "--seed", type=int, default=None, help="Random seed (same seed, same frames).  [default: 0]"
)
@click.option(
    "--camera-size",
    callback=_parse_size,
    default=None,
    help="Camera image size WIDTHxHEIGHT, px.  [default: 640x480]",
)
@click.option(
    "--camera-fps",
    type=FiniteFloat(min=0, min_open=True, max=1000),
    default=None,
    help="Camera frame rate, frames/s.  [default: 30]",
)
@click.option(
    "--camera-mount",
    type=click.Choice(["auto", "up", "down", "forward"]),
    default=None,
    help="Where the camera looks: up at ice / down at a seafloor (auto), or forward, "
    "tilted toward the surface by sim.camera.forward_tilt_deg.  [default: auto]",
)
@click.option(
    "--surface",
    type=click.Choice(["ice", "seafloor"]),
    default=None,
    help="Ice underside above the vehicle, or a seafloor below.  [default: ice]",
)
@workers_option
@config_option
@click.option(
    "--show-config",
    is_flag=True,
    default=False,
    help="Print the effective [sim] config as TOML and exit.",
)
@overwrite_option
@verbosity_options
@click.pass_context
def command(
    ctx,
    out,
    duration,
    scenario,
    fmt,
    seed,
    camera_size,
    camera_fps,
    camera_mount,
    surface,
    workers,
    config_path,
    show_config,
    overwrite,
):
    """Render a synthetic dive into folder OUT: camera frames, sonar pings, ground truth.

    Writes OUT/mission.mcap (ROS 2: CompressedImage/Image, CameraInfo, ProjectedSonarImage,
    PoseStamped) and/or the folder layout (camera/, sonar/, camera.yaml, sonar.yaml,
    ground_truth.csv), plus OUT/scenario.json. Refuses a non-empty OUT without --overwrite.
    """
    import sys

    from uwfuse.config import stage_config
    from uwfuse.config_doc import commented_toml
    from uwfuse.sim.mission import simulate

    cfg = stage_config(config_path, "sim")
    top = {}
    if duration is not None:
        if duration <= 0:
            raise click.BadParameter("must be > 0 s", param_hint="--duration")
        top["duration_s"] = duration
    if scenario is not None:
        top["scenario"] = scenario
    if seed is not None:
        top["seed"] = seed
    if surface is not None:
        top["surface"] = surface
    cam = _camera_overrides(camera_size, camera_fps, camera_mount)
    if cam:
        top["camera"] = cam
    if top:
        cfg = cfg.replace(**top)
    cfg.validate()
    cfg.camera.validate()
    if show_config:
        click.echo(commented_toml({"sim": cfg}), nl=False)
        return
    formats = ("mcap", "folder") if fmt == "both" else (fmt,)
    bar = None
    progress = None
    if show_progress(ctx):
        bar = click.progressbar(length=1, label="rendering", file=sys.stderr)
        bar.__enter__()

        def progress(done: int, total: int) -> None:
            bar.length = total
            bar.update(done - bar.pos)

    try:
        simulate(
            cfg, out, formats=formats, overwrite=overwrite, progress=progress,
            workers=workers,
        )  # fmt: skip
    finally:
        if bar is not None:
            bar.__exit__(None, None, None)
