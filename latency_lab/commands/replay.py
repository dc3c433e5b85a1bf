"""``latency-lab replay TRACE``: a logged tracker trace through the delay line and the simulator.

The trace's eye poses (as recorded, from the arm's counts) go through the delay line at
``--latency-ms`` and into the JIT renderer simulator with the chosen viewpoint-update policy
(``--update``). It writes into ``--out``:

``metrics.csv``
    One row per frame: ``frame, t_s``, the measured motion-to-photon latency
    (``latency_mean_ms``, ``latency_max_ms``), the registration error in
    views (``s_err_rms``, ``s_err_max``) and in pixels of swim (``swim_rms_px``,
    ``swim_max_px``), ``flagged_lines``, ``no_pose_lines`` (lines latched before the first
    delayed pose: left out of the latency figures, which are empty (``nan``) for a frame
    with no other line) and ``clamped_lines`` (lines that show a view outside the light
    field, drawn at its first or last view; their ``s_err`` and swim are of the unclamped
    coefficients).
With ``--display-response SPEC`` (:mod:`renderer_sim.persistence`: ``crt:TAU_MS``, ``hold``,
``hold:RISE_MS,FALL_MS``, ``strobe:DUTY``, ``measured:FILE``) each frame also gets
``persist_error_rms_px`` (the swim as perceived over the light's duration, the light-weighted
mean per line, RMS over the lines) and ``persist_blur_rms_px`` (its smear: the weighted
standard deviation per line, RMS over the lines); the summary gives them over the run with
``persist_delay_ms``, the latency the persistence adds for a steady motion.
``lines.csv`` (``--per-line``)
    One row per drawn line of every frame: latch time, latency of its first and last pixel,
    registration error and swim.
``latency_across_frame.png``, ``registration_error.png`` (and ``.svg`` of each)
    Latency down the raster lines of the middle frame (it grows down the frame for
    ``frame:K``, stays flat per scanline), and the swim and the registration error over
    time, each in its own panel (:mod:`analysis.sim_figures`).
``frames/`` (``--save-frames``), ``--video FILE``
    The rendered frames.

It prints the simulated seconds, the wall seconds and ``real-time factor: N`` (simulated
seconds per wall second of simulation and output; loading the compiled kernels before it
starts is timed apart).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, BinaryIO, Literal

import numpy as np

from labio import write_atomic
from latency_lab.commands._replay_seq import (
    SEQ_LINE_COLUMNS,
    SeqOptions,
    add_sequence_arguments,
    seq_options,
)
from latency_lab.errors import CLIError, user_path
from latency_lab.outdir import OutputFolder, add_force_argument, refuse_data_tree
from latency_lab.pipeline import default_lightfield, drawn, stage_info
from latency_lab.stimulus import Stage, add_stage_arguments, resolve_stage
from protocols import StudyConfig, load_study
from renderer_sim import (
    JITRenderer,
    LineLog,
    PoseTimeline,
    RenderConfig,
    RendererInputError,
    kernels,
    parse_policy,
)
from renderer_sim.display import PngSequenceWriter, VideoWriter
from renderer_sim.lightfield2 import LightField2
from renderer_sim.persistence import DisplayResponse, parse_response, perceived
from renderer_sim.seq_render import CONTENT_SUMMARY_COLUMNS
from renderer_sim.simulator2 import T_SUMMARY_COLUMNS, JITRenderer2
from tracker import DelayLine, read_trace

__all__ = ["METRIC_COLUMNS", "add_arguments", "replay"]

METRIC_COLUMNS = ("frame", "t_s", "latency_mean_ms", "latency_max_ms", "s_err_rms",
                  "s_err_max", "swim_rms_px", "swim_max_px", "flagged_lines", "no_pose_lines",
                  "clamped_lines")
PERSIST_COLUMNS = ("persist_error_rms_px", "persist_blur_rms_px")
LINE_COLUMNS = ("frame", "line", "eye", "latch_t_ns", "sample_t_ns", "latency_first_ms",
                "latency_last_ms", "s_err_rms", "s_err_max", "swim_px", "flags")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = ("Replay a tracker trace (tracker record, or a session's traces/) through "
                     "the delay line at --latency-ms and the JIT light-field renderer "
                     "simulator; write per-frame metrics, plots and optionally the frames.")
    p.add_argument("trace", metavar="TRACE")
    p.add_argument("--latency-ms", type=float, required=True, metavar="L",
                   help="latency injected by the delay line")
    p.add_argument("--update", default="scanline", metavar="POLICY",
                   help="viewpoint update: pixel, scanline (the default, the hardware), "
                        "lines:N or frame:K")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="replay only the first S seconds")
    p.add_argument("--out", default="replay-out", metavar="DIR",
                   help="output directory (default ./replay-out): new, empty or an earlier "
                        "replay's (replaced whole)")
    add_force_argument(p, "replay", "--out DIR")
    p.add_argument("--save-frames", action="store_true", help="write every frame as PNG")
    p.add_argument("--video", metavar="FILE", help="write the frames as a video (imageio)")
    p.add_argument("--per-line", action="store_true", help="also write lines.csv")
    p.add_argument("--stereo", choices=("line", "field"), default=None,
                   help="red/green anaglyph stereo, interlaced per line or per field")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--config", metavar="study.toml",
                   help="take the light field and the geometry from this study config's "
                        "[stimulus] and [geometry] (default: the built-in ones)")
    add_stage_arguments(p, frames="--save-frames/--video")
    p.add_argument("--allow-truncated", action="store_true",
                   help="replay a trace whose last line was cut off, dropping that line "
                        "(as tracker inspect does); without it such a trace is refused")
    p.add_argument("--display-response", metavar="SPEC", default=None,
                   help="the display's light after a line is written: crt:TAU_MS, hold, "
                        "hold:RISE_MS[,FALL_MS], strobe:DUTY or measured:FILE.csv; adds the "
                        "perceived error and smear to metrics.csv and the summary")
    p.add_argument("--vq", metavar="CODES[:BLOCK]",
                   help="draw the light field vector-quantised: CODES codewords (2-65536) of "
                        "BLOCK samples, 2x2x2x2 (t, s, y, x; the default) or 4x4 (a tile in a "
                        "view); the kernel decodes per fetched sample (a 1-axis field is "
                        "drawn as a 2-axis one of one row, blocks 1x2x2x2)")
    add_sequence_arguments(p)  # --content-policy, --latency-applies
    p.add_argument("--stream", metavar="NAME",
                   help="TRACE is an XDF recording (*.xdf): replay this pose stream "
                        "(default: its only one)")
    p.set_defaults(func=_cmd)


def _write_csv(path: Path, cols: tuple[str, ...], rows: dict[str, np.ndarray]) -> None:
    def write(fh: BinaryIO) -> None:
        text = io.TextIOWrapper(fh, encoding="utf-8", newline="")
        w = csv.writer(text)
        w.writerow(cols)
        for i in range(len(rows[cols[0]])):
            w.writerow([_cell(rows[c][i]) for c in cols])
        text.flush()
        text.detach()  # the binary file stays open for write_atomic to sync and rename

    write_atomic(path, write)


def _cell(v: Any) -> str:
    if isinstance(v, float | np.floating):
        return f"{float(v):.6g}"
    return str(int(v)) if isinstance(v, np.integer | int) else str(v)


def replay(trace: str | os.PathLike[str], latency_ms: float, *, update: str = "scanline",
           duration_s: float | None = None, out_dir: str | os.PathLike[str] = "replay-out",
           save_frames: bool = False, video: str | None = None, per_line: bool = False,
           stereo: Literal["line", "field"] | None = None, plots: bool = True,
           allow_truncated: bool = False, force: bool = False,
           kernel: Literal["numpy", "numba", "gl"] | None = None,
           config: str | os.PathLike[str] | None = None, video_mode: str | None = None,
           lightfield: str | os.PathLike[str] | None = None,
           stream: str | None = None, display_response: str | None = None,
           vq: str | None = None, content_policy: str | None = None,
           latency_applies: str | None = None) -> dict[str, Any]:
    """Replay ``trace`` at ``latency_ms`` (see the module notes); returns the summary.

    ``vq`` (``"CODES[:BLOCK]"``) draws the light field compressed by vector quantisation
    (:mod:`renderer_sim.vq`); the summary's ``vq`` says how (size, ratio, PSNR of the field
    and of the middle frame against the uncompressed one).

    A light-field sequence (the config's ``stimulus.sequence``, or ``lightfield`` a sequence
    folder) is drawn by :class:`~renderer_sim.seq_render.SequenceRenderer`, the latency split
    by ``latency_applies`` (the config's, or this argument): see
    :mod:`latency_lab.commands._replay_seq`. Its summary adds ``content_err_rms_ms`` and
    ``content_err_max_ms``, and its ``stimulus`` the content policy and the latency split.

    ``trace`` may be an XDF recording (``*.xdf``): its pose stream ``stream`` (default the
    only one) is replayed (:mod:`tracker.xdf`).

    The light field and the geometry are the study ``config``'s (``[stimulus]``,
    ``[geometry]``; default the built-in ones), with ``video_mode`` and ``lightfield`` over
    them; they are checked before anything is written, and the summary records them
    (``stimulus``, ``geometry``).

    ``out_dir`` follows the output-folder policy (:mod:`latency_lab.outdir`): it is checked
    before the replay, written whole and renamed into place; ``force`` moves a foreign folder
    aside. A ``video`` inside ``out_dir`` goes with it; one elsewhere must not be inside
    participant data. See :func:`_replay_into` for the rest.
    """
    args = {"trace": str(trace), "latency_ms": latency_ms, "update": update,
            "duration": duration_s, "out": str(out_dir), "save_frames": save_frames,
            "video": video, "per_line": per_line, "stereo": stereo, "plots": plots,
            "allow_truncated": allow_truncated, "force": force, "kernel": kernel,
            **({"stream": stream} if stream is not None else {}),
            **({"display_response": display_response} if display_response else {}),
            **({"vq": vq} if vq else {}),
            **({"content_policy": content_policy} if content_policy else {}),
            **({"latency_applies": latency_applies} if latency_applies else {})}
    vq_spec = None if vq is None else _vq_spec(vq, kernel)
    try:
        response = None if display_response is None else parse_response(display_response)
    except RendererInputError as e:
        raise CLIError(str(e)) from None
    stage = _stage(config, video_mode, lightfield)
    seq = seq_options(stage, config, content_policy, latency_applies, vq)
    folder = OutputFolder(out_dir, "replay", force=force, arguments=args)
    if video:
        refuse_data_tree(video, "replay", what="--video")
    with folder.writing() as tmp:
        res = _replay_into(trace, latency_ms, update=update, duration_s=duration_s,
                           out_dir=tmp, save_frames=save_frames,
                           video=str(folder.staged(video)) if video else None,
                           per_line=per_line, stereo=stereo, plots=plots,
                           allow_truncated=allow_truncated, kernel=kernel, stage=stage,
                           stream=stream, response=response, vq=vq_spec, seq=seq)
        res["files"] = {k: str(folder.final(v)) for k, v in res["files"].items()}
    return res


def _replay_into(trace: str | os.PathLike[str], latency_ms: float, *, update: str = "scanline",
                 duration_s: float | None = None, out_dir: str | os.PathLike[str] = "replay-out",
                 save_frames: bool = False, video: str | None = None, per_line: bool = False,
                 stereo: Literal["line", "field"] | None = None, plots: bool = True,
                 allow_truncated: bool = False,
                 kernel: Literal["numpy", "numba", "gl"] | None = None,
                 stage: Stage | None = None, stream: str | None = None,
                 response: DisplayResponse | None = None,
                 vq: tuple[int, str | None] | None = None,
                 seq: SeqOptions | None = None) -> dict[str, Any]:
    """Replay ``trace`` at ``latency_ms`` into ``out_dir`` as it is; returns the summary.

    A trace whose last line was cut off is refused unless ``allow_truncated``; what was cut
    short (a dropped line, a missing ``#end``) is listed in the summary's ``warnings``.
    """
    if not (np.isfinite(latency_ms) and 0 <= latency_ms <= 1000):
        raise CLIError(f"--latency-ms must be in [0, 1000], got {latency_ms!r}")
    if duration_s is not None and not duration_s > 0:
        raise CLIError(f"--duration must be > 0, got {duration_s!r}")
    with user_path(trace):
        tr = read_trace(trace, allow_truncated=allow_truncated, stream=stream)
    warnings: list[str] = []
    if tr.dropped_lines:
        warnings.append(f"{trace}: dropped {tr.dropped_lines} truncated last line "
                        "(--allow-truncated): the recording was cut short")
    elif not tr.complete:
        warnings.append(f"{trace}: no #end line: the recording was cut short (its rows are "
                        "complete and are replayed)")
    t = np.asarray(tr.samples.t_ns, np.int64)
    if t.size < 2:
        raise CLIError(f"{trace}: the trace holds fewer than 2 samples")
    t = t - t[0]
    keep = slice(None) if duration_s is None else t <= round(duration_s * 1e9)
    t, left, right = t[keep], tr.left[keep], tr.right[keep]
    if np.any(np.diff(t) <= 0):
        raise CLIError(f"{trace}: sample times must increase")
    # the policy string is checked here; kernel None keeps RenderConfig's default
    cfg = (RenderConfig(policy=update, stereo=stereo) if kernel is None else
           RenderConfig(policy=update, stereo=stereo, kernel=kernel))
    if stage is not None:  # the study's video mode and host loop
        cfg = dataclasses.replace(cfg, **stage.renderer_config())
    lat_ns = round(latency_ms * 1e6)
    inj_ns = lat_ns
    if seq is not None:  # the delay line delays the poses by the viewpoint part only
        lat_ns = seq.split_ns(lat_ns)[0]
    dl = DelayLine(6, lat_ns, mode="linear", max_latency_ns=lat_ns + 1)  # the pose of t - L
    dl.push(t, np.hstack([left, right]))
    # The simulated raster starts once the delayed pose exists.
    q = t[t >= t[0] + lat_ns]
    if q.size < 2:
        raise CLIError(f"{trace}: the trace is shorter than the latency")
    d = dl.query(q)
    cfg_host = cfg.host
    # The raster starts once the host loop has latched a delayed pose.
    t0 = int(q[0]) + cfg_host.delay_ns + cfg_host.period_ns
    delayed = PoseTimeline(q - t0, d.pose[:, :3], d.pose[:, 3:], sample_t_ns=d.sample_t_ns - t0)
    truth = PoseTimeline(q - t0, d.true_pose[:, :3], d.true_pose[:, 3:])
    two = stage.lightfield2 if stage is not None else None  # a 2-axis light field
    vq_info: dict[str, Any] | None = None
    r: JITRenderer
    if seq is not None and stage is not None:  # a light-field sequence
        r = seq.renderer(stage, cfg, inj_ns)
        if cfg.kernel == "gl":
            warnings.append("--kernel gl: a light-field sequence is drawn by the CPU kernel "
                            f"({kernels.cpu_kernel('gl')}); the GL kernel draws one light "
                            "field")
    elif vq is not None:
        two, r, vq_info = _vq_renderer(two or LightField2.from_lightfield(
            stage.lightfield if stage is not None else default_lightfield()), cfg, vq,
            delayed)
    else:
        r = JITRenderer(stage.lightfield if stage is not None else default_lightfield(),
                        cfg) if two is None else JITRenderer2(two, cfg)
    extra = (T_SUMMARY_COLUMNS if two is not None  # vertical error and swim
             else CONTENT_SUMMARY_COLUMNS if seq is not None else ())
    m = cfg.mode
    n_frames = int(m.ns_to_ticks(int(delayed.t_ns[-1]))) // m.frame_ticks
    if n_frames < 1:
        raise CLIError(f"{trace}: less than one frame of poses after the latency")
    out = Path(out_dir)
    sinks: list[PngSequenceWriter | VideoWriter] = []
    with user_path(out):
        out.mkdir(parents=True, exist_ok=True)
        if save_frames:
            sinks.append(PngSequenceWriter(out / "frames"))
    if video:
        with user_path(video):
            sinks.append(VideoWriter(video, fps=m.refresh_hz))
    line_cols = LINE_COLUMNS + (("t_err_rms", "swim_v_px") if two is not None else
                                (SEQ_LINE_COLUMNS if seq is not None else ()))
    lines: dict[str, list[np.ndarray]] = {c: [] for c in line_cols}
    mid = n_frames // 2
    mid_log: LineLog | None = None
    per_frame = bool(sinks or per_line or response is not None
                     or parse_policy(cfg.policy).kind == "pixel")
    cols = METRIC_COLUMNS + extra + (PERSIST_COLUMNS if response is not None else ())
    delay_ms = None
    # Load (or compile) the kernels before the clock starts: the factor is the simulator's.
    w0 = time.perf_counter()
    if per_frame:
        r.render_frame(delayed, 0, truth=truth, metrics_only=not sinks)
    else:
        r.metrics(delayed, range(1), truth=truth)
    warm = time.perf_counter() - w0
    w0 = time.perf_counter()
    try:
        if per_frame:
            rows: dict[str, list[float]] = {c: [] for c in cols}
            for f in range(n_frames):
                res = r.render_frame(delayed, f, truth=truth, metrics_only=not sinks)
                for s in sinks:
                    s.write(drawn(res))
                rows["frame"].append(f)
                for c in METRIC_COLUMNS[2:] + extra:
                    rows[c].append(res.summary[c])
                lg = res.log
                if response is not None:
                    pc = perceived(lg, truth, cfg, r.lf.geometry.pixel_pitch_m, response)
                    rows["persist_error_rms_px"].append(pc.error_rms_px)
                    rows["persist_blur_rms_px"].append(pc.blur_rms_px)
                    delay_ms = pc.delay_ms
                if f == mid:
                    mid_log = lg
                if per_line:
                    lines["frame"].append(np.full(lg.line.size, f))
                    lines["line"].append(lg.line)
                    lines["eye"].append(lg.eye)
                    lines["latch_t_ns"].append(lg.latch_t_ns)
                    lines["sample_t_ns"].append(lg.sample_t_ns)
                    lines["latency_first_ms"].append(lg.latency_first_ns / 1e6)
                    lines["latency_last_ms"].append(lg.latency_last_ns / 1e6)
                    lines["s_err_rms"].append(lg.s_err_rms)
                    lines["s_err_max"].append(lg.s_err_max)
                    lines["swim_px"].append(lg.swim_px)
                    lines["flags"].append(lg.flags)
                    for c in line_cols[len(LINE_COLUMNS):]:  # LineLog2's, SeqLineLog's
                        lines[c].append(getattr(lg, c))
            met = {c: np.asarray(v) for c, v in rows.items()}
        else:
            met = r.metrics(delayed, range(n_frames), truth=truth)
            mid_log = r.render_frame(delayed, mid, truth=truth, metrics_only=True).log
    finally:
        for s in sinks:
            s.close()
    wall = time.perf_counter() - w0
    try:
        run = r.run_summary(met)
    except RendererInputError as e:
        raise CLIError(f"--update {cfg.policy}: no line of the {n_frames} frames latched a "
                       f"delayed pose of {trace} (each latch came before the first), so there "
                       "is no latency to measure: use a shallower policy or a longer trace"
                       ) from e
    met["t_s"] = np.asarray(met["frame"]) * m.frame_ns / 1e9
    _write_csv(out / "metrics.csv", cols, met)
    files = {"metrics": out / "metrics.csv"}
    if per_line:
        _write_csv(out / "lines.csv", line_cols,
                   {c: np.concatenate(v) for c, v in lines.items()})
        files["lines"] = out / "lines.csv"
    sim_s = n_frames * m.frame_ns / 1e9
    if plots and mid_log is not None:
        files.update(_plots(out, mid_log, met, latency_ms, str(cfg.policy), m.name))
    if save_frames:
        files["frames"] = out / "frames"
    if video:
        files["video"] = Path(video)
    return {
        "trace": str(trace), "latency_ms": latency_ms, "update": str(cfg.policy),
        "frames": n_frames, "simulated_s": sim_s, "wall_s": wall, "warmup_s": warm,
        "realtime_factor": sim_s / wall if wall > 0 else float("inf"),
        "latency_mean_ms": run["latency_mean_ms"],
        "latency_max_ms": run["latency_max_ms"],
        "no_pose_lines": run["no_pose_lines"], "clamped_lines": run["clamped_lines"],
        "swim_rms_px": float(np.sqrt(np.mean(np.asarray(met["swim_rms_px"]) ** 2))),
        "s_err_rms": float(np.sqrt(np.mean(np.asarray(met["s_err_rms"]) ** 2))),
        **{c: float(np.sqrt(np.mean(np.asarray(met[c]) ** 2)))
           for c in ("swim_v_rms_px", "t_err_rms") if c in extra},
        **(seq.summary(met) if seq is not None else {}),
        **({} if response is None else {
            "display_response": str(response), "persist_delay_ms": delay_ms,
            **{c: float(np.sqrt(np.mean(np.asarray(met[c]) ** 2))) for c in PERSIST_COLUMNS}}),
        "files": {k: str(v) for k, v in files.items()},
        "warnings": warnings,
        **({"vq": vq_info} if vq_info is not None else {}),
        **_stage_summary(r, stage, mid_log, left, right,
                         seq.record(inj_ns) if seq is not None else None),
    }


def _vq_spec(spec: str, kernel: str | None) -> tuple[int, str | None]:
    """``--vq CODES[:BLOCK]``, checked before anything is written."""
    from renderer_sim.vq import parse_block

    codes, _, block = spec.partition(":")
    try:
        n = int(codes)
    except ValueError:
        raise CLIError(f"--vq: CODES must be an integer, got {codes!r} (e.g. --vq 256 or "
                       "--vq 256:4x4)") from None
    if not 2 <= n <= 65536:
        raise CLIError(f"--vq: CODES must be in [2, 65536], got {n}")
    if block:
        try:
            parse_block(block)
        except RendererInputError as e:
            raise CLIError(f"--vq: {e}") from None
    if kernel == "gl":
        raise CLIError("--vq draws with the numba or numpy kernel, not --kernel gl")
    return n, block or None


def _vq_renderer(two: LightField2, cfg: RenderConfig, vq: tuple[int, str | None],
                 timeline: PoseTimeline) -> tuple[LightField2, JITRenderer, dict[str, Any]]:
    """The VQ renderer of ``two`` and the summary's ``vq``: the codebook, what the kernel
    reads, the field's PSNR and the middle frame's against the uncompressed renderer's."""
    from renderer_sim.vq import VQRenderer2, compress_lightfield

    n, block = vq
    block = block or ("2x2x2x2" if two.n_rows > 1 else "1x2x2x2")
    t0 = time.perf_counter()
    planes = compress_lightfield(two.grey() if (cfg.stereo is not None and two.is_color)
                                 else two, n, block=block)
    train_s = time.perf_counter() - t0
    r = VQRenderer2(two, cfg, planes=planes)
    m = cfg.mode
    mid = max(0, int(m.ns_to_ticks(int(timeline.t_ns[-1]))) // m.frame_ticks // 2)
    # The check draws on renderers of its own: the replay's starts afresh.
    a = drawn(VQRenderer2(two, cfg, planes=planes).render_frame(timeline, mid))
    b = drawn(JITRenderer2(two, cfg).render_frame(timeline, mid))
    mask = r.view_mask()

    def db(mse: float) -> float:
        return float("inf") if mse == 0 else 10 * math.log10(255.0**2 / mse)

    d = np.asarray(a, np.float64)[mask] - np.asarray(b, np.float64)[mask]
    nbytes = r.vq_nbytes
    return two, r, {
        "codes": max(p.n_codes for p in planes), "block": block, "megabytes": nbytes / 2**20,
        "compression_ratio": two.data.nbytes / nbytes,
        "field_psnr_db": db(float(np.mean([p.mse for p in planes]))),
        "frame_psnr_db": db(float(np.mean(d * d))), "frame": mid, "train_s": train_s}


def _stage(config: str | os.PathLike[str] | None, video_mode: str | None,
           lightfield: str | os.PathLike[str] | None) -> Stage:
    """The light field and geometry of a replay (checked before anything is written)."""
    study = StudyConfig()
    if config is not None:
        with user_path(config):
            study = load_study(config)
    return resolve_stage(study, source=str(config) if config else "the built-in study design",
                         video_mode_name=video_mode,
                         lightfield=None if lightfield is None else str(lightfield),
                         allow_2axis=True, allow_sequence=True)


def _stage_summary(r: JITRenderer, stage: Stage | None, mid_log: LineLog | None,
                   left: np.ndarray, right: np.ndarray,
                   seq: dict[str, Any] | None = None) -> dict[str, Any]:
    """``stimulus`` and ``geometry`` of the summary: the viewing distance is the trace's
    median eye depth; ``ds_median_lsb``/``ds_p10_lsb`` the median and 10th percentile of
    the per-pixel step |δ| over the middle frame's lines, in fixed-point LSB."""
    info = stage.info() if stage is not None else stage_info(r)
    if seq is not None:  # a sequence's content policy and latency split
        info["stimulus"].update(seq)
    geo = info["geometry"]
    geo["viewing_distance_m"] = float(np.median(np.concatenate([left[:, 2], right[:, 2]])))
    geo["viewing_distance_source"] = "the trace's median eye depth"
    if mid_log is not None and r.config.fixed is not None:
        ds = np.abs(np.asarray(mid_log.ds_fx, dtype=np.float64))
        geo["ds_median_lsb"] = float(np.median(ds)) if ds.size else None
        geo["ds_p10_lsb"] = float(np.percentile(ds, 10)) if ds.size else None
    return info


def _plots(out: Path, log: LineLog, met: dict[str, np.ndarray], latency_ms: float,
           policy: str, mode: str) -> dict[str, Path]:
    """The two plots (:mod:`analysis.sim_figures`: PNG at 300 dpi and SVG each)."""
    from analysis import figures as figs
    from analysis import sim_figures

    files = {}
    files["latency_plot"] = sim_figures.latency_across_frame_figure(
        np.asarray(log.line), log.latency_first_ns / 1e6, log.latency_last_ns / 1e6,
        out / "latency_across_frame.png",
        title=f"Latency across frame {log.frame} ({policy}, {latency_ms:g} ms injected, {mode})")
    files["error_plot"] = sim_figures.registration_figure(
        met["t_s"], met["swim_rms_px"], met["s_err_rms"], out / "registration_error.png",
        title=f"Registration error over time ({policy}, {latency_ms:g} ms)")
    files["latency_plot_svg"] = figs.svg_path(files["latency_plot"])
    files["error_plot_svg"] = figs.svg_path(files["error_plot"])
    return files


def _cmd(args: argparse.Namespace) -> int:
    res = replay(args.trace, args.latency_ms, update=args.update, duration_s=args.duration,
                 out_dir=args.out, save_frames=args.save_frames, video=args.video,
                 per_line=args.per_line, stereo=args.stereo,
                 allow_truncated=args.allow_truncated, force=args.force, kernel=args.kernel,
                 config=args.config, video_mode=args.video_mode, lightfield=args.lightfield,
                 stream=args.stream, display_response=args.display_response, vq=args.vq,
                 content_policy=args.content_policy, latency_applies=args.latency_applies)
    for w in res["warnings"]:
        print(f"latency-lab replay: warning: {w}", file=sys.stderr)
    if args.json:
        print(json.dumps(res))
        return 0
    print(f"replayed {res['trace']} at {res['latency_ms']:g} ms, update {res['update']}: "
          f"{res['frames']} frames")
    print(f"measured latency: mean {res['latency_mean_ms']:.3f} ms, max "
          f"{res['latency_max_ms']:.3f} ms; swim RMS {res['swim_rms_px']:.3f} px")
    if "display_response" in res:
        print(f"display response {res['display_response']}: perceived swim RMS "
              f"{res['persist_error_rms_px']:.3f} px, smear RMS "
              f"{res['persist_blur_rms_px']:.3f} px, {res['persist_delay_ms']:.3f} ms added "
              "for a steady motion")
    if "vq" in res:
        v = res["vq"]
        print(f"vector-quantised: {v['codes']} codewords of {v['block']}, {v['megabytes']:.2f} "
              f"MiB ({v['compression_ratio']:.1f}:1); field {v['field_psnr_db']:.2f} dB, "
              f"frame {v['frame']} {v['frame_psnr_db']:.2f} dB against the uncompressed "
              f"(trained in {v['train_s']:.1f} s)")
    if "content_err_rms_ms" in res:
        st = res["stimulus"]
        sp = st["latency_split_ms"]
        print(f"sequence: {st['frames']} frames at {st['fps']} fps, content policy "
              f"{st['content_policy']}; latency applied to {st['latency_applies']} "
              f"(viewpoint {sp['viewpoint']:g} ms, content {sp['content']:g} ms); content-time "
              f"error RMS {res['content_err_rms_ms']:.3f} ms, max "
              f"{res['content_err_max_ms']:.3f} ms")
    print(f"lines latched before the first pose (left out of the latency): "
          f"{res['no_pose_lines']}; lines clamped to an edge view: {res['clamped_lines']}")
    st, geo = res["stimulus"], res["geometry"]
    print(f"stimulus: {st.get('path') or st['name']} ({'x'.join(map(str, st['shape']))}, "
          f"sha256 {str(st.get('sha256'))[:12]}); video mode {geo['video_mode']} "
          f"({geo['pixel_clock_hz'] / 1e6:.3f} MHz), capture line {geo['capture_z_m']:g} m, "
          f"eyes at {geo['viewing_distance_m']:.3f} m")
    print(f"simulated seconds: {res['simulated_s']:.3f}")
    print(f"wall seconds: {res['wall_s']:.3f} (kernels loaded in {res['warmup_s']:.2f} s "
          f"before, not counted)")
    print(f"real-time factor: {res['realtime_factor']:.1f}")
    print(f"metrics: {res['files']['metrics']}")
    return 0
