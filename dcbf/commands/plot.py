"""Figures of trained students. `dcbf plot boundary`: the teacher's and the student's boundaries for one logged state;
`dcbf plot curves`: the learning curves of a training run.

The heat map is the teacher's constraint margin min_i (Lf h_i + Lg h_i u + alpha h_i) over
the (a, omega) box (m/s^2), its zero level dashed (the teacher's admissible set is where it is
>= 0), the student's eps-boundary (where ||u_safe^(u) - u|| = eps) in another colour, and the
logged u_nom, beside the three camera frames t-2D, t-D, t.

`dcbf plot curves RUN` draws RUN's per-epoch held-out metrics (logged MSE, selection score, precision and recall,
boundary IoU, visibility accuracy and recall per distance band, the at-rest creep and yaw shares, the training loss)
with each stage's best epoch marked. RUN is a `dcbf train` out folder, a `dcbf distill` folder (one curve per
training stage: train, round1, ...) or a curves CSV (`metrics.csv`, a shipped `student_edge/pretrained/SCENE.curves.csv`).

  dcbf plot boundary student:lobby runs/data/lobby --state 1200 --out boundary.png
  dcbf plot curves runs/distill/lobby --out curves.png
"""

from __future__ import annotations

import argparse
import sys

HELP = "figures: boundary (teacher margin vs student eps-boundary over the action box for one state), curves (learning curves)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="figure", metavar="FIGURE", required=True)
    b = sub.add_parser("boundary", help="teacher margin and student boundary over (a, omega) for one logged state")
    b.add_argument("checkpoint", metavar="CKPT", help="student checkpoint file or student:SCENE")
    b.add_argument("dataset", metavar="DATASET", help="dataset folder")
    b.add_argument("--state", type=int, required=True, help="transition row of the logged state")
    b.add_argument("--out", required=True, help="image file to write (png, pdf, svg)")
    b.add_argument("--grid", type=int, default=121, help="grid points per action axis (default 121)")
    b.add_argument("--eps", type=float, default=0.05, help="intervention threshold of the student's boundary (default 0.05)")
    c = sub.add_parser("curves", help="learning curves of a dcbf train folder, a dcbf distill folder (one per stage) or a curves CSV")
    c.add_argument("run", metavar="RUN", help="dcbf train out folder, dcbf distill folder, or a metrics.csv / SCENE.curves.csv file")
    c.add_argument("--out", required=True, help="image file to write (png, pdf, svg)")


def run(args: argparse.Namespace) -> int:
    from student_edge.curves import stages_of
    from student_edge.plots import boundary_figure, curves_figure

    try:
        if args.figure == "curves":
            path = curves_figure(stages_of(args.run), args.out, title=f"learning curves of {args.run}")
        else:
            path = boundary_figure(args.checkpoint, args.dataset, args.state, args.out, grid=args.grid, eps=args.eps)
    except ValueError as err:
        print(f"dcbf plot: error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0
