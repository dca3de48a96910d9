"""The animation of a run (``redres animate``): the arm drawn from the recorded joint
states, as a GIF or an mp4.

Draws the arm from the recorded joint states: the points of every link come from
Pinocchio's forward kinematics of the model rebuilt from the bag's parameters
(``oMi`` translations of the joints and the task frame, :func:`redres_analysis.plots.arm_points`),
never from hand-written formulas. Also drawn: the desired path, the actual path traced
so far, a time label (with k and any parameter change so far).

Playback is real time by default: frame j shows the recorded state at
``t0 + j * speed / fps`` (the nearest step at or before it), and the file plays at ``fps``
frames per second. GIF with Pillow, as matplotlib's PillowWriter does, but with one fixed palette
(GIF stores frame durations in 1/100 s, so fps values that do not divide 100 play slightly
off; all frames are held in memory until written); mp4 needs ffmpeg (piped raw frames).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from redres_core.errors import RedresError

FORMATS = (".gif", ".mp4")


def frame_rows(t: np.ndarray, *, fps: float, speed: float) -> np.ndarray:
    """Row index of each frame: the last step at or before ``t0 + j * speed / fps``.

    The final state is always the last frame.
    """
    if t.size == 0:
        return np.zeros(0, dtype=int)
    span = float(t[-1] - t[0])
    step = speed / fps
    count = int(math.floor(span / step + 1e-9)) + 1
    times = t[0] + np.arange(count) * step
    rows = np.searchsorted(t, times + 1e-12, side="right") - 1
    rows = np.clip(rows, 0, t.size - 1)
    if rows[-1] != t.size - 1:
        rows = np.append(rows, t.size - 1)
    return rows


def _ffmpeg(out: Path) -> str:
    import shutil

    exe = shutil.which("ffmpeg")
    if exe is None:
        raise RedresError(f"cannot write '{out}': ffmpeg is not installed (mp4 needs it); "
                               "write a .gif instead (--out FILE.gif)")
    return exe


class _GifSink:
    """Frames -> GIF with Pillow (as matplotlib's PillowWriter, but with one fixed palette
    taken from a representative frame: ~10x faster than an adaptive palette per frame)."""

    def __init__(self, out: Path, fps: float, palette_from: Any) -> None:
        from PIL import Image

        self._image = Image
        self.out = out
        self.duration_ms = 1000.0 / fps
        self.palette = palette_from.convert("RGB").quantize(
            colors=255, method=Image.Quantize.MEDIANCUT)
        self.frames: list[Any] = []

    def add(self, rgba: Any) -> None:
        self.frames.append(rgba.convert("RGB").quantize(palette=self.palette,
                                                        dither=self._image.Dither.NONE))

    def close(self) -> None:
        first, *rest = self.frames
        first.save(self.out, save_all=True, append_images=rest, loop=0,
                   duration=self.duration_ms, optimize=False)


class _Mp4Sink:
    """Frames -> H.264 mp4 through an ffmpeg pipe (raw RGBA in)."""

    def __init__(self, out: Path, fps: float, size: tuple[int, int]) -> None:
        import subprocess

        self.out = out
        w, h = size
        cmd = [_ffmpeg(out), "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgba",
               "-s", f"{w}x{h}", "-r", f"{fps:g}", "-i", "-", "-vf",
               "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264", "-pix_fmt", "yuv420p",
               str(out)]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)

    def add(self, rgba: Any) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(rgba.tobytes())

    def close(self) -> None:
        _, err = self.proc.communicate()
        if self.proc.returncode != 0:
            line = (err.decode(errors="replace").strip().splitlines() or ["?"])[-1]
            raise RedresError(f"ffmpeg failed writing '{self.out}': {line}")


def _limits(s: Any, arms: np.ndarray) -> tuple[float, float, float, float]:
    pts = [arms.reshape(-1, 2)]
    for arr in (s.rd, s.r):
        fin = arr[np.isfinite(arr).all(axis=1)]
        if fin.size:
            pts.append(fin)
    allp = np.concatenate(pts)
    reach = 0.0
    try:
        reach = float(sum(s.params.get("robot.link_lengths", [])))
    except TypeError:
        pass
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    if reach > 0.0:  # a steady view: the whole reachable disk if not too far off
        lo = np.minimum(lo, [-reach, -reach])
        hi = np.maximum(hi, [reach, reach])
    pad = 0.06 * float((hi - lo).max() or 1.0)
    return float(lo[0] - pad), float(hi[0] + pad), float(lo[1] - pad), float(hi[1] + pad)


def animate(s: Any, out: Path, *, fps: float = 25.0, speed: float = 1.0,
            dpi: int = 80) -> int:
    """Write the animation of run ``s`` to ``out`` (.gif or .mp4); return the frame count.

    The static parts are drawn once; each frame restores them and draws only the arm, the
    trace and the label (blitting on an Agg canvas).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from PIL import Image

    from redres_analysis.plots import _change_groups, arm_points, format_value, run_title

    mp4 = out.suffix.lower() == ".mp4"
    if mp4:
        _ffmpeg(out)
    rows = frame_rows(s.t, fps=fps, speed=speed)
    rows = rows[np.isfinite(s.q[rows]).all(axis=1)]
    if rows.size == 0:
        raise RedresError(f"{s.path or s.label}: no finite joint state to animate")
    arms = np.stack([arm_points(s, s.q[i]) for i in rows])      # (F, points, 2)

    fig = Figure(figsize=(6.4, 6.0), dpi=dpi, layout="constrained")
    canvas = FigureCanvasAgg(fig)
    ax = fig.subplots()
    x0, x1, y0, y1 = _limits(s, arms)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{run_title(s)}\nplayback ×{speed:g}", fontsize=9.5)
    ax.plot(s.rd[:, 0], s.rd[:, 1], "-", color="tab:blue", lw=4.0, alpha=0.3,
            solid_capstyle="round", label="desired r$_d$")
    ax.plot([0.0], [0.0], "s", color="k", ms=8, label="base")
    (trace,) = ax.plot([], [], "-", color="tab:red", lw=1.4, label="actual f(q) so far",
                       animated=True)
    (arm,) = ax.plot([], [], "-o", color="0.25", lw=3.0, ms=5, mfc="white",
                     solid_capstyle="round", label="arm", animated=True)
    (tip,) = ax.plot([], [], "o", color="tab:red", ms=6, animated=True)
    label = ax.text(0.02, 0.98, "", transform=ax.transAxes, va="top", ha="left",
                    fontsize=10, family="monospace", animated=True,
                    bbox={"boxstyle": "round,pad=0.3", "fc": "white", "ec": "0.7",
                          "alpha": 0.9})
    ax.legend(loc="lower left", fontsize=8)
    canvas.draw()                          # layout + static artists, once
    fig.set_layout_engine("none")
    background = canvas.copy_from_bbox(fig.bbox)
    groups = _change_groups(s)
    k_text = format_value(float(s.params["k"]))
    size = canvas.get_width_height()

    def render(f: int) -> Any:
        i = int(rows[f])
        pts = arms[f]
        canvas.restore_region(background)
        arm.set_data(pts[:, 0], pts[:, 1])
        tip.set_data([pts[-1, 0]], [pts[-1, 1]])
        trace.set_data(s.r[: i + 1, 0], s.r[: i + 1, 1])
        t = float(s.t[i])
        changed = [(tc, text) for tc, text in groups if tc <= t + 1e-12]
        k_now = format_value(float(s.k[i])) if math.isfinite(s.k[i]) else k_text
        extra = (f"\nat {changed[-1][0]:.3f} s: {changed[-1][1]}" if changed else "")
        label.set_text(f"t = {t:6.3f} s   k = {k_now}{extra}")
        for artist in (trace, arm, tip, label):
            ax.draw_artist(artist)
        return Image.frombuffer("RGBA", size, canvas.buffer_rgba(), "raw", "RGBA", 0, 1)

    try:
        sink: Any = (_Mp4Sink(out, fps, size) if mp4
                     else _GifSink(out, fps, render(len(rows) - 1)))
        for f in range(len(rows)):
            sink.add(render(f))
        sink.close()
    except OSError as err:
        raise RedresError(f"cannot write '{out}': {err.strerror or err}") from err
    return int(rows.size)


__all__ = ["FORMATS", "animate", "frame_rows"]
