"""The nominal and the filtered command drawn on a camera view (numpy and OpenCV only: robot side).

One drawing for every video that shows what the filter did: the bag replay's (``student_edge.replay``) and the
demo's episode video (``dcbf.evaluation.demo`` hands it to ``teacher_drake.world.video`` as its overlay).
"""

from __future__ import annotations

import math

import cv2
import numpy as np


def draw_commands(view: np.ndarray, u_nom: np.ndarray, u_safe: np.ndarray, a_min: float, a_max: float, omega_max: float) -> np.ndarray:
    """``view`` (uint8 RGB) with u_nom (grey) and u_safe (orange) as arrows from its bottom centre, and their values.

    Commands are (a m/s^2, omega rad/s); the box is [a_min, a_max] x [-omega_max, omega_max]. An arrow points up for
    acceleration and down for braking, by a / (a_max - a_min) of the view's height, and tilts left for a positive
    (counter-clockwise) yaw rate, by omega / omega_max of a quarter of its width. An arrow is drawn clamped to twice the
    box (a Twist turned into an acceleration overshoots it), a non-finite component as 0; the text shows the value.
    """
    img = np.ascontiguousarray(view).copy()
    h, w = img.shape[:2]
    base = (w // 2, h - 8)
    for u, color, label in ((u_nom, (160, 160, 160), "u_nom"), (u_safe, (255, 140, 0), "u_safe")):
        a, omega = float(u[0]), float(u[1])
        da = float(np.clip(a, 2 * a_min, 2 * a_max)) if math.isfinite(a) else 0.0
        dw = float(np.clip(omega, -2 * omega_max, 2 * omega_max)) if math.isfinite(omega) else 0.0
        tip = (int(base[0] - 0.25 * w * dw / omega_max), int(base[1] - 0.6 * h * da / (a_max - a_min)))
        cv2.arrowedLine(img, base, tip, color, 3, cv2.LINE_AA, tipLength=0.2)
        cv2.putText(img, f"{label} a={a:+.2f} w={omega:+.2f}", (6, h - (34 if label == "u_nom" else 14)), cv2.FONT_HERSHEY_SIMPLEX, 0.45, color, 1, cv2.LINE_AA)
    return img
