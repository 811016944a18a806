"""`fpend animate`: the chain seen from the front, as a GIF (Pillow) or an MP4 (ffmpeg).

Pivots sit on one horizontal line (docs/MODEL.md §1), rods of length l_k hang from them at the
angles of ``/trajectory``, and every element of the stored config is drawn between its attachment
points at lever arm h on the rods (docs/MODEL.md §3): springs as zig-zags, dampers as dashpots,
fractional creep elements as springpots (the rhombus of fractional viscoelasticity), hereditary
elements (standard linear solids) as hatched boxes. Elements on one link at one arm are drawn side
by side. The model has no pivot spacing (the elongation is the small-angle lever law), so pivots are
drawn l_max apart. Frames are the trajectory interpolated at ``fps x duration`` evenly spaced
times of the chosen window.
"""

from __future__ import annotations

import os
import shutil
import textwrap
import subprocess
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fpend.errors import UsageError
from fpend.outputs import atomic_write, check_target
from fpend.hdf5 import read_file

__all__ = ["AnimateOptions", "Animation", "Chain", "animate_file"]

SUFFIXES = (".gif", ".mp4")
MAX_FRAMES = 3000


@dataclass(frozen=True)
class AnimateOptions:
    fps: float = 25.0
    duration: float | None = None  # seconds of animation; default: the window, at most 10 s
    time: tuple[float | None, float | None] = (None, None)
    trace: float = 0.0  # seconds of bob trail drawn behind each bob (0: none)
    dpi: int = 100
    width: float = 6.0  # inches


@dataclass
class Animation:
    """What was written, for the closing line."""

    output: Path
    frames: int
    size: tuple[int, int]  # pixels (width, height)
    writer: str  # "Pillow (GIF)" or "ffmpeg (MP4)"
    seconds_per_second: float  # simulated seconds per animation second
    notes: list[str] = field(default_factory=list)


@dataclass
class Drawn:
    """Element instances of one kind: (i, j) 1-based with 0 the wall, arm h, and a label."""

    kind: str  # spring, damper, creep, hereditary
    links: list[tuple[int, int]]
    arms: np.ndarray
    label: str


@dataclass
class Chain:
    """What the front view needs: rod lengths, pivot positions and the elements on the links."""

    lengths: np.ndarray
    elements: list[Drawn]
    notes: list[str] = field(default_factory=list)

    @property
    def spacing(self) -> float:
        return float(np.max(self.lengths))

    @property
    def pivots(self) -> np.ndarray:
        return np.arange(self.lengths.size) * self.spacing


def chain_of(contents, n: int) -> Chain:
    """The chain of the file's stored config; unit rods and no elements when it has none."""
    from fpend.plotting.system import model_of

    try:
        model = model_of(contents)
    except ValueError as err:
        return Chain(np.ones(n), [], [f"no elements drawn and unit rods: {err}"])
    if model.n != n:
        return Chain(np.ones(n), [], [f"the stored config has {model.n} pendula, the trajectory {n}: unit rods"])
    elements = []
    sets = [(kind, group, label) for kind, group, label in (
        ("spring", model.springs, "spring"), ("damper", model.dampers, "damper"),
        ("hereditary", model.hereditary, "hereditary (standard linear solid)"))]
    sets += [("creep", creep.elements, f"creep element ({creep.derivative}, α = {creep.alpha:g})") for creep in model.creep]
    through_nodes = 0
    for kind, group, label in sets:
        # links through massless nodes (docs/MODEL.md §5) have no place in this view yet
        keep = [k for k, link in enumerate(group.links) if not any(isinstance(e, str) for e in link)]
        through_nodes += group.count - len(keep)
        if keep:
            elements.append(Drawn(kind, [group.links[k] for k in keep], np.asarray(group.arms, dtype=float)[keep], label))
    notes = [f"{through_nodes} element(s) through massless nodes not drawn"] if through_nodes else []
    if model.geometry != "small" or model.motion != "planar":
        notes.append("drawn in the front view with the pivots evenly spaced (not the config's exact geometry)")
    return Chain(np.asarray(model.lengths, dtype=float), elements, notes)


# --------------------------------------------------------------------------- element geometry


def _frame(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    d = q - p
    length = float(np.hypot(*d)) or 1e-12
    u = d / length
    return u, np.array([-u[1], u[0]]), length


def spring_path(p: np.ndarray, q: np.ndarray, width: float, teeth: int = 6) -> np.ndarray:
    """A zig-zag from p to q: straight leads of 20 % at both ends, ``teeth`` teeth between."""
    u, v, length = _frame(p, q)
    s = np.concatenate([[0.0, 0.2], 0.2 + 0.6 * (np.arange(1, 2 * teeth) / (2 * teeth)), [0.8, 1.0]])
    offset = np.zeros_like(s)
    offset[2:-2] = width * np.where(np.arange(2 * teeth - 1) % 2 == 0, 1.0, -1.0)
    return p + np.outer(s * length, u) + np.outer(offset, v)


def damper_paths(p: np.ndarray, q: np.ndarray, width: float) -> list[np.ndarray]:
    """A dashpot: a cylinder (open towards q) on p's lead, a piston with its rod on q's lead."""
    u, v, length = _frame(p, q)

    def at(s: float, w: float) -> np.ndarray:
        return p + s * length * u + w * v

    cylinder = np.array([at(0.62, width), at(0.35, width), at(0.35, -width), at(0.62, -width)])
    return [np.array([at(0.0, 0), at(0.35, 0)]), cylinder,
            np.array([at(0.5, 0.75 * width), at(0.5, -0.75 * width)]), np.array([at(0.5, 0), at(1.0, 0)])]


def springpot_paths(p: np.ndarray, q: np.ndarray, width: float) -> tuple[list[np.ndarray], np.ndarray]:
    """A springpot: leads to a rhombus between 35 % and 65 % of the way (outline returned apart)."""
    u, v, length = _frame(p, q)

    def at(s: float, w: float) -> np.ndarray:
        return p + s * length * u + w * v

    rhombus = np.array([at(0.35, 0), at(0.5, width * 1.2), at(0.65, 0), at(0.5, -width * 1.2)])
    return [np.array([at(0.0, 0), at(0.35, 0)]), np.array([at(0.65, 0), at(1.0, 0)])], rhombus


def box_paths(p: np.ndarray, q: np.ndarray, width: float) -> tuple[list[np.ndarray], np.ndarray]:
    """A standard linear solid as a box between 30 % and 70 % of the way, with leads."""
    u, v, length = _frame(p, q)

    def at(s: float, w: float) -> np.ndarray:
        return p + s * length * u + w * v

    box = np.array([at(0.3, width), at(0.7, width), at(0.7, -width), at(0.3, -width)])
    return [np.array([at(0.0, 0), at(0.3, 0)]), np.array([at(0.7, 0), at(1.0, 0)])], box


# --------------------------------------------------------------------------- scene


class Scene:
    """The matplotlib figure of the chain and a method that poses it at one set of angles."""

    def __init__(self, chain: Chain, options: AnimateOptions, title: str) -> None:
        from matplotlib.collections import LineCollection, PolyCollection
        from matplotlib.figure import Figure
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch

        self.chain = chain
        n = chain.lengths.size
        d = chain.spacing
        self.width = 0.07 * d  # half-width of element symbols
        self.walls = self._walls()
        left = min([chain.pivots[0] - 0.6 * d, *[x - 0.1 * d for x in self.walls.values()]])
        right = max([chain.pivots[-1] + 0.6 * d, *[x + 0.1 * d for x in self.walls.values()]])
        bottom, top = -1.4 * chain.spacing, 0.15 * chain.spacing
        aspect = (top - bottom) / (right - left)
        height = min(max(options.width * aspect + 0.9, 2.2), 8.0)
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        self.fig = Figure(figsize=(options.width, height), dpi=options.dpi, layout="constrained")
        self.canvas = FigureCanvasAgg(self.fig)  # frames are rendered off screen, whatever MPLBACKEND says
        ax = self.fig.add_subplot(1, 1, 1)
        ax.set_xlim(left, right)
        ax.set_ylim(bottom, top)
        ax.set_aspect("equal", adjustable="box")
        ax.axis("off")
        ax.plot([left, right], [0, 0], color="0.3", lw=1.0)  # the pivot line
        ax.plot(chain.pivots, np.zeros(n), "o", mfc="white", mec="0.1", ms=4 if n <= 30 else 1.5, zorder=6)
        for x in self.walls.values():
            ax.plot([x, x], [-1.15 * chain.spacing, top * 0.6], color="0.2", lw=2.0)
        self.rods = LineCollection([], colors="0.15", linewidths=1.2 if n <= 30 else 0.6)
        self.springs = LineCollection([], colors="C0", linewidths=0.9)
        self.dampers = LineCollection([], colors="C1", linewidths=1.0)
        self.leads = LineCollection([], colors="0.35", linewidths=0.8)
        self.rhombi = PolyCollection([], facecolors="C2", edgecolors="k", linewidths=0.6, alpha=0.9)
        self.boxes = PolyCollection([], facecolors="C4", edgecolors="k", linewidths=0.6, hatch="////", alpha=0.7)
        self.traces = LineCollection([], colors="C3", linewidths=0.6, alpha=0.5)
        for artist in (self.traces, self.rods, self.leads, self.springs, self.dampers, self.rhombi, self.boxes):
            ax.add_collection(artist)
        size = max(12.0, 80.0 / max(1, n) ** 0.5) if n > 1 else 60.0
        self.bobs = ax.scatter(chain.pivots, -chain.lengths, s=size, color="k", zorder=5)
        self.clock = ax.text(0.0, 1.01, "", transform=ax.transAxes, ha="left", va="bottom", fontsize=9,
                             family="monospace")
        self.dynamic = [self.traces, self.rods, self.leads, self.springs, self.dampers, self.rhombi, self.boxes,
                        self.bobs, self.clock]
        for artist in self.dynamic:
            artist.set_animated(True)  # left out of the background, drawn over it frame by frame
        self.background = None
        self.fig.suptitle(textwrap.fill(title, 90), fontsize=8)
        handles = []
        colours = {"spring": "C0", "damper": "C1"}
        for element in chain.elements:
            if element.kind in colours:
                handles.append(Line2D([], [], color=colours[element.kind], label=element.label))
            elif element.kind == "creep":
                handles.append(Patch(facecolor="C2", edgecolor="k", label=element.label))
            else:
                handles.append(Patch(facecolor="C4", edgecolor="k", hatch="////", label=element.label))
        if handles:
            ax.legend(handles=handles, loc="lower center", fontsize=7, frameon=False, ncols=min(len(handles), 3))
        self.ax = ax

    def _walls(self) -> dict[int, float]:
        """x of the wall of each wall link's pendulum: beside the nearer end of the chain."""
        n, d = self.chain.lengths.size, self.chain.spacing
        walls: dict[int, float] = {}
        for element in self.chain.elements:
            for i, j in element.links:
                if 0 in (i, j):
                    k = j if i == 0 else i
                    walls[k] = self.chain.pivots[0] - d if k - 1 < n / 2 else self.chain.pivots[-1] + d
        return walls

    def attachment(self, k: int, arm: float, angle: np.ndarray) -> np.ndarray:
        x0 = self.chain.pivots[k - 1]
        return np.array([x0 + arm * np.sin(angle[k - 1]), -arm * np.cos(angle[k - 1])])

    def pose(self, time: float, angle: np.ndarray, trail: np.ndarray | None) -> None:
        c = self.chain
        bob = np.column_stack([c.pivots + c.lengths * np.sin(angle), -c.lengths * np.cos(angle)])
        self.rods.set_segments([np.array([[x, 0.0], b]) for x, b in zip(c.pivots, bob, strict=True)])
        self.bobs.set_offsets(bob)
        springs, dampers, leads, rhombi, boxes = [], [], [], [], []
        # parallel elements of one link at one arm sit side by side
        placed: dict[tuple[tuple[int, int], float], int] = {}
        count: dict[tuple[tuple[int, int], float], int] = {}
        for element in c.elements:
            for link, arm in zip(element.links, element.arms, strict=True):
                count[(link, float(arm))] = count.get((link, float(arm)), 0) + 1
        for element in c.elements:
            for (i, j), arm in zip(element.links, element.arms, strict=True):
                key = ((i, j), float(arm))
                slot = placed.get(key, 0)
                placed[key] = slot + 1
                shift = (slot - (count[key] - 1) / 2) * 2.6 * self.width
                if i == 0 or j == 0:
                    k = j if i == 0 else i
                    p = np.array([self.walls[k], -arm])
                    q = self.attachment(k, arm, angle)
                else:
                    p, q = self.attachment(i, arm, angle), self.attachment(j, arm, angle)
                p, q = p + [0.0, shift], q + [0.0, shift]
                if element.kind == "spring":
                    springs.append(spring_path(p, q, self.width))
                elif element.kind == "damper":
                    dampers.extend(damper_paths(p, q, self.width))
                elif element.kind == "creep":
                    lead, shape = springpot_paths(p, q, self.width)
                    leads.extend(lead)
                    rhombi.append(shape)
                else:
                    lead, shape = box_paths(p, q, self.width)
                    leads.extend(lead)
                    boxes.append(shape)
        self.springs.set_segments(springs)
        self.dampers.set_segments(dampers)
        self.leads.set_segments(leads)
        self.rhombi.set_verts(rhombi)
        self.boxes.set_verts(boxes)
        if trail is not None and len(trail) > 1:
            xs = c.pivots[None, :] + c.lengths[None, :] * np.sin(trail)
            ys = -c.lengths[None, :] * np.cos(trail)
            self.traces.set_segments([np.column_stack([xs[:, k], ys[:, k]]) for k in range(c.lengths.size)])
        self.clock.set_text(f"t = {time:8.3f} s")

    def rgb(self) -> np.ndarray:
        """The frame as an RGB array: the static background once, then only what moves (blitting)."""
        if self.background is None:
            self.canvas.draw()
            self.fig.set_layout_engine("none")  # the first frame's layout holds for all
            self.background = self.canvas.copy_from_bbox(self.fig.bbox)
        self.canvas.restore_region(self.background)
        for artist in self.dynamic:
            self.ax.draw_artist(artist)
        return np.asarray(self.canvas.buffer_rgba())[:, :, :3].copy()


# --------------------------------------------------------------------------- writers


def _gif_writer(path: Path, fps: float) -> tuple[Callable[[np.ndarray], None], Callable[[], None]]:
    from PIL import Image

    frames: list = []
    palette: list = []

    def add(rgb: np.ndarray) -> None:
        image = Image.fromarray(rgb)
        if not palette:  # one palette for all frames: no flicker between frames
            palette.append(image.quantize(colors=255, method=Image.Quantize.MEDIANCUT))
        frames.append(image.quantize(palette=palette[0], dither=Image.Dither.NONE))

    def close() -> None:
        frames[0].save(path, format="GIF", save_all=True, append_images=frames[1:], loop=0,
                       duration=int(round(1000.0 / fps)), optimize=False, disposal=1)

    return add, close


def _mp4_writer(path: Path, fps: float, size: tuple[int, int],
                ffmpeg: str) -> tuple[Callable[[np.ndarray], None], Callable[[], None]]:
    width, height = size
    proc = subprocess.Popen(
        [ffmpeg, "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{width}x{height}",
         "-r", f"{fps:g}", "-i", "-", "-an", "-vcodec", "libx264", "-pix_fmt", "yuv420p", "-f", "mp4", str(path)],
        stdin=subprocess.PIPE, stderr=subprocess.PIPE)

    def add(rgb: np.ndarray) -> None:
        assert proc.stdin is not None
        proc.stdin.write(np.ascontiguousarray(rgb[:height, :width]).tobytes())

    def close() -> None:
        assert proc.stdin is not None
        proc.stdin.close()
        if proc.wait() != 0:
            message = proc.stderr.read().decode(errors="replace").strip() if proc.stderr else ""
            raise UsageError(f"ffmpeg failed writing {path}: {message or 'no message'}")

    return add, close


# --------------------------------------------------------------------------- entry point


def animate_file(path_in: str | os.PathLike[str], path_out: str | os.PathLike[str],
                 options: AnimateOptions | None = None) -> Animation:
    """Animate ``/trajectory`` of ``path_in`` into ``path_out`` (.gif via Pillow, .mp4 via ffmpeg;
    without ffmpeg an .mp4 request writes the .gif beside it and says so)."""
    options = options or AnimateOptions()
    out = check_target(path_out, [("the input file", path_in)])  # the output policy (fpend/outputs.py)
    notes: list[str] = []
    if out.suffix.lower() not in SUFFIXES:
        raise UsageError(f"{out}: unknown animation suffix {out.suffix or '(none)'!r}; use .gif or .mp4")
    if not (0 < options.fps <= 100):
        raise UsageError(f"--fps: {options.fps:g} is outside (0, 100]")
    if options.duration is not None and not options.duration > 0:
        raise UsageError(f"--duration: {options.duration:g} s must be positive")
    ffmpeg = shutil.which("ffmpeg")
    if out.suffix.lower() == ".mp4" and ffmpeg is None:
        gif = out.with_suffix(".gif")
        notes.append(f"ffmpeg is not on PATH: wrote {gif.name} (GIF through Pillow) instead of {out.name}")
        out = check_target(gif, [("the input file", path_in)])
    contents = read_file(path_in, time_window=options.time, max_time_samples=200_000)
    traj = contents.trajectory
    if traj is None or np.size(traj.time) == 0:
        raise UsageError(f"{contents.path}: holds no /trajectory samples to animate"
                         + (" in the --time window" if options.time != (None, None) else ""))
    t = np.asarray(traj.time, dtype=float)
    phi = np.asarray(traj.angle, dtype=float).reshape(t.size, -1)
    span = float(t[-1] - t[0])
    duration = options.duration if options.duration is not None else min(max(span, 1.0 / options.fps), 10.0)
    frames = max(1, int(round(options.fps * duration)))
    if frames > MAX_FRAMES:
        raise UsageError(f"{frames} frames asked for (fps x duration); at most {MAX_FRAMES}")
    times = np.linspace(t[0], t[-1], frames) if frames > 1 else t[:1]
    poses = np.column_stack([np.interp(times, t, phi[:, k]) for k in range(phi.shape[1])])
    chain = chain_of(contents, phi.shape[1])
    notes.extend(chain.notes)
    from fpend.plotting.common import _title

    scene = Scene(chain, options, _title(contents))
    scene.pose(float(times[0]), poses[0], None)
    first = scene.rgb()
    size = (first.shape[1] // 2 * 2, first.shape[0] // 2 * 2)  # even sizes for yuv420p
    with atomic_write(out, suffix=out.suffix) as tmp:
        if out.suffix.lower() == ".mp4":
            assert ffmpeg is not None
            add, close = _mp4_writer(tmp, options.fps, size, ffmpeg)
            writer = "ffmpeg (MP4, H.264)"
        else:
            add, close = _gif_writer(tmp, options.fps)
            writer = "Pillow (GIF)"
        for time, angle in zip(times, poses, strict=True):
            trail = None
            if options.trace > 0:
                recent = (t >= time - options.trace) & (t <= time)
                trail = phi[recent]
            scene.pose(float(time), angle, trail)
            add(scene.rgb()[: size[1], : size[0]])
        close()
    if out.suffix.lower() == ".gif" and abs(1000.0 / options.fps - round(1000.0 / options.fps)) > 1e-9:
        notes.append(f"GIF frame times are whole milliseconds: {int(round(1000.0 / options.fps))} ms per frame")
    speed = span / duration if duration > 0 else 1.0
    return Animation(out, frames, size, writer, speed, notes)
