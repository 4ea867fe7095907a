"""Draw the documentation's figures from the project's own data (run from the repository root).

    python docs/figures/make_figures.py [--out docs/figures]

Writes:
- ``gripper_tcp.png``: the Robotiq 2F-85 collision boxes of ``grippers/robotiq_2f85.json`` in the
  TCP frame, two orthographic views (x–z, y–z) and a 3-D view, with the TCP axes, the two
  contacts of an example grasp, the closing volume and the approach back-off swept by each box;
- ``camera_conventions.png``: the OpenCV and OpenGL camera axes side by side.

Every number drawn is read from the gripper file (``load_gripper``) and from ``SamplingConfig``;
nothing here is a second copy of the gripper.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE_WIDTH_M = 0.06  # contact distance of the example grasp drawn (any width ≤ max_width)
PART_COLOURS = {"finger_pad": "#4c72b0", "linkage": "#55a868", "palm": "#8172b2"}
AXIS_COLOURS = {"x": "#d62728", "y": "#2ca02c", "z": "#1f77b4"}


def _part_colour(name: str) -> str:
    for prefix, colour in PART_COLOURS.items():
        if name.startswith(prefix):
            return colour
    return "#999999"


def _rectangles(ax, gripper, horizontal: int, sweep_m: float) -> None:
    """Each box projected on (horizontal axis, z), its approach sweep hatched below it."""
    from matplotlib.patches import Rectangle

    for name, lo, hi in zip(gripper.part_names, gripper.box_min, gripper.box_max, strict=True):
        colour = _part_colour(name)
        width, height = hi[horizontal] - lo[horizontal], hi[2] - lo[2]
        ax.add_patch(
            Rectangle(
                (lo[horizontal], lo[2]),
                width,
                height,
                facecolor=colour,
                alpha=0.45,
                edgecolor=colour,
            )
        )
        ax.add_patch(
            Rectangle(
                (lo[horizontal], lo[2] - sweep_m),
                width,
                sweep_m,
                facecolor="none",
                edgecolor=colour,
                hatch="///",
                linewidth=0.4,
                alpha=0.35,
            )
        )
    lo, hi = gripper.closing_min, gripper.closing_max
    ax.add_patch(
        Rectangle(
            (lo[horizontal], lo[2]),
            hi[horizontal] - lo[horizontal],
            hi[2] - lo[2],
            facecolor="#ffbf00",
            alpha=0.25,
            edgecolor="#b8860b",
            linestyle="--",
            linewidth=1.2,
        )
    )


def _axes_arrows(ax, horizontal: str, length: float = 0.03) -> None:
    """The TCP axes in a 2-D view: the horizontal axis and z, drawn from the origin."""
    for name, vector in ((horizontal, (length, 0.0)), ("z", (0.0, length))):
        ax.annotate(
            "",
            xy=vector,
            xytext=(0.0, 0.0),
            arrowprops=dict(arrowstyle="-|>", color=AXIS_COLOURS[name], linewidth=2),
        )
        ax.text(
            vector[0] * 1.15 + (0.003 if name == "z" else 0.0),
            vector[1] * 0.9 - (0.006 if name != "z" else 0.0),
            f"+{name}",
            color=AXIS_COLOURS[name],
            fontsize=11,
            fontweight="bold",
        )
    ax.plot([0.0], [0.0], "ko", markersize=4)


def _box_edges(lo: np.ndarray, hi: np.ndarray):
    corners = np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    for i in range(8):
        for j in range(i + 1, 8):
            if np.count_nonzero(corners[i] != corners[j]) == 1:
                yield corners[[i, j]]


def draw_gripper(out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from da2_tasks.config import SamplingConfig
    from da2_tasks.grasps.gripper import load_gripper

    sampling = SamplingConfig()
    gripper = load_gripper(sampling.gripper)
    sweep = sampling.approach_distance_m
    half_width = EXAMPLE_WIDTH_M / 2.0
    contacts = {"contact 1": (half_width, 0.0, 0.0), "contact 2": (-half_width, 0.0, 0.0)}

    fig = plt.figure(figsize=(15, 6.2))
    grid = fig.add_gridspec(1, 3, width_ratios=[1.15, 0.75, 1.1], wspace=0.28)
    z_low = float(gripper.box_min[:, 2].min()) - sweep - 0.01
    z_high = 0.045
    for column, (horizontal, label) in enumerate(((0, "x"), (1, "y"))):
        ax = fig.add_subplot(grid[0, column])
        _rectangles(ax, gripper, horizontal, sweep)
        if horizontal == 0:  # the example object between the fingers, and the contacts
            ax.add_patch(
                plt.Rectangle(
                    (-half_width, -0.02), EXAMPLE_WIDTH_M, 0.045, facecolor="#cccccc", alpha=0.6
                )
            )
            ax.text(-0.012, 0.015, "object", ha="center", fontsize=8, color="#555555")
            for name, point in contacts.items():
                ax.plot(point[0], point[2], "X", color="black", markersize=9)
                ax.text(
                    point[0] + (0.003 if point[0] > 0 else -0.003),
                    point[2] + 0.006,
                    name,
                    ha="left" if point[0] > 0 else "right",
                    fontsize=8,
                )
            ax.annotate(
                "",
                xy=(gripper.max_width_m / 2, -0.036),
                xytext=(-gripper.max_width_m / 2, -0.036),
                arrowprops=dict(arrowstyle="<->", color="black", linewidth=0.8),
            )
            ax.text(
                0.0,
                -0.033,
                f"max_width = {gripper.max_width_m * 1000:.0f} mm",
                ha="center",
                fontsize=8,
            )
        else:
            ax.plot(0.0, 0.0, "X", color="black", markersize=9)
            ax.text(0.004, 0.006, "contacts 1, 2\n(on the x axis)", fontsize=8)
        _axes_arrows(ax, label)
        bottom = float(gripper.box_min[:, 2].min())
        ax.axhline(bottom, color="#666666", linewidth=0.6, linestyle=":")
        ax.text(
            gripper.box_min[:, horizontal].min(),
            bottom - sweep / 2,
            f"approach back-off\n{sweep * 1000:.0f} mm along −z\n(swept, hatched)",
            fontsize=7.5,
            ha="left",
            va="center",
        )
        extent = float(
            np.abs(np.r_[gripper.box_min[:, horizontal], gripper.box_max[:, horizontal]]).max()
        )
        ax.set_xlim(-extent - 0.012, extent + 0.012)
        ax.set_ylim(z_low, z_high)
        ax.set_aspect("equal")
        ax.set_xlabel(
            f"{label}_tcp [m]" + ("  (closing axis: contact 2 → contact 1)" if label == "x" else "")
        )
        ax.set_ylabel("z_tcp [m]  (approach: palm → fingertips)")
        ax.set_title(
            f"{label}–z view (looking along {'+y' if label == 'x' else '−x'})", fontsize=10
        )
        ax.grid(True, linewidth=0.3)

    ax3 = fig.add_subplot(grid[0, 2], projection="3d")
    for name, lo, hi in zip(gripper.part_names, gripper.box_min, gripper.box_max, strict=True):
        for edge in _box_edges(lo, hi):
            ax3.plot(*edge.T, color=_part_colour(name), linewidth=1.0)
    for edge in _box_edges(gripper.closing_min, gripper.closing_max):
        ax3.plot(*edge.T, color="#b8860b", linewidth=0.8, linestyle="--")
    for name, vector in (("x", (1, 0, 0)), ("y", (0, 1, 0)), ("z", (0, 0, 1))):
        ax3.quiver(0, 0, 0, *(0.04 * np.array(vector)), color=AXIS_COLOURS[name], linewidth=2)
        ax3.text(
            *(0.048 * np.array(vector)), f"+{name}", color=AXIS_COLOURS[name], fontweight="bold"
        )
    for name, point in contacts.items():
        ax3.scatter(*point, color="black", marker="X", s=40)
        ax3.text(point[0], point[1], point[2] + 0.008, name.replace("contact ", "c"), fontsize=8)
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]")
    ax3.set_box_aspect(np.ptp(np.r_[gripper.box_min, gripper.box_max], axis=0))
    ax3.view_init(elev=22, azim=-58)
    ax3.set_title("3-D view (+y = z × x)", fontsize=10)

    legend = [
        Patch(facecolor=c, alpha=0.45, label=p.replace("_", " ")) for p, c in PART_COLOURS.items()
    ]
    legend += [
        Patch(
            facecolor="#ffbf00",
            alpha=0.25,
            edgecolor="#b8860b",
            linestyle="--",
            label="closing volume",
        ),
        Patch(facecolor="none", edgecolor="#555555", hatch="///", label="approach sweep"),
        Line2D(
            [],
            [],
            marker="X",
            color="black",
            linestyle="none",
            label=f"contacts (example w = {EXAMPLE_WIDTH_M * 1000:.0f} mm)",
        ),
    ]
    fig.legend(handles=legend, loc="lower center", ncol=6, fontsize=9, frameon=False)
    fig.suptitle(
        f"{gripper.name}: collision boxes in the TCP frame (origin = midpoint of the contacts)",
        fontsize=12,
    )
    path = out / "gripper_tcp.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def draw_cameras(out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from da2_tasks.scenes.cameras import CV_FROM_GL

    fig = plt.figure(figsize=(9, 4.2))
    conventions = (
        ("OpenCV (stored: T_world_camera)", np.eye(3)),
        ("OpenGL (pyrender)", CV_FROM_GL[:3, :3]),
    )
    for column, (title, axes) in enumerate(conventions):
        ax = fig.add_subplot(1, 2, column + 1, projection="3d")
        # Draw in a display frame where the image plane is vertical: display = (x, z, −y) of OpenCV.
        to_display = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
        for k, name in enumerate("xyz"):
            vector = to_display @ axes[:, k]  # the convention's axis, in OpenCV coordinates
            ax.quiver(
                0, 0, 0, *vector, color=AXIS_COLOURS[name], linewidth=2, arrow_length_ratio=0.15
            )
            ax.text(*(1.15 * vector), f"+{name}", color=AXIS_COLOURS[name], fontweight="bold")
        frustum = np.array(
            [[-0.5, 1.5, 0.35], [0.5, 1.5, 0.35], [0.5, 1.5, -0.35], [-0.5, 1.5, -0.35]]
        )
        for corner in frustum:
            ax.plot(*np.c_[np.zeros(3), corner], color="#888888", linewidth=0.6)
        ax.plot(*np.r_[frustum, frustum[:1]].T, color="#888888", linewidth=0.8)
        ax.text(0, 1.6, 0.4, "scene", fontsize=7, color="#555555")
        ax.set_xlim(-1, 1)
        ax.set_ylim(-1, 1.6)
        ax.set_zlim(-1, 1)
        ax.set_axis_off()
        ax.view_init(elev=18, azim=-35)
        ax.set_title(title, fontsize=10)
    fig.suptitle(
        "T_cv = T_gl · diag(1, −1, −1, 1): same optical centre, y and z flipped", fontsize=10
    )
    path = out / "camera_conventions.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "figures")
    args = parser.parse_args(argv)
    if str(ROOT) not in sys.path:  # run from a checkout without installing the package
        sys.path.insert(0, str(ROOT))
    args.out.mkdir(parents=True, exist_ok=True)
    for path in (draw_gripper(args.out), draw_cameras(args.out)):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
