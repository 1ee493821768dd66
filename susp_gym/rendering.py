"""A picture of the quarter car, drawn with numpy alone (no pygame, no matplotlib).

Displacements are magnified (``SCALE`` pixels per metre) so that a centimetre of
body motion is visible; the road is drawn over one second behind and ahead of
the car, which sits in the middle of the frame.
"""

from __future__ import annotations

import numpy as np

WIDTH, HEIGHT = 320, 240
SCALE = 400.0  # px per m: the paper road's 0.1 m bump is 40 px
WINDOW_S = 1.0  # s of road shown either side of the car
GROUND_Y = 205.0  # px: road level at z_r = 0
WHEEL_R = 16.0  # px
WHEEL_TO_BODY = 64.0  # px between wheel centre and body bottom at rest
BODY_W, BODY_H = 120.0, 34.0

SKY = (245, 247, 250)
ROAD = (120, 120, 125)
WHEEL = (40, 40, 45)
BODY = (52, 101, 164)
SPRING = (200, 120, 40)
DAMPER = (90, 90, 90)
PUSH = (60, 160, 80)
PULL = (200, 60, 60)


def _fill_rect(img: np.ndarray, x0: float, y0: float, x1: float, y1: float, color: tuple[int, int, int]) -> None:
    h, w, _ = img.shape
    xa, xb = sorted((round(x0), round(x1)))
    ya, yb = sorted((round(y0), round(y1)))
    img[max(ya, 0) : min(yb, h), max(xa, 0) : min(xb, w)] = color


def _fill_circle(img: np.ndarray, cx: float, cy: float, r: float, color: tuple[int, int, int]) -> None:
    h, w, _ = img.shape
    y0, y1 = max(int(cy - r), 0), min(int(cy + r) + 1, h)
    x0, x1 = max(int(cx - r), 0), min(int(cx + r) + 1, w)
    if y0 >= y1 or x0 >= x1:
        return
    yy, xx = np.mgrid[y0:y1, x0:x1]
    mask = (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r
    img[y0:y1, x0:x1][mask] = color


def _line(img: np.ndarray, p0: tuple[float, float], p1: tuple[float, float], color: tuple[int, int, int]) -> None:
    n = int(max(abs(p1[0] - p0[0]), abs(p1[1] - p0[1]))) * 2 + 2
    xs = np.linspace(p0[0], p1[0], n)
    ys = np.linspace(p0[1], p1[1], n)
    h, w, _ = img.shape
    for dx in (0, 1):
        for dy in (0, 1):
            xi = np.clip(np.round(xs).astype(int) + dx, 0, w - 1)
            yi = np.clip(np.round(ys).astype(int) + dy, 0, h - 1)
            img[yi, xi] = color


def render_frame(
    state: np.ndarray,
    t: float,
    road_times: np.ndarray,
    road_heights: np.ndarray,
    force_fraction: float,
) -> np.ndarray:
    """An RGB frame (HEIGHT, WIDTH, 3) uint8 of the car at time ``t``.

    Args:
        state: True state ``[z_s, z_s', z_u, z_u']`` (m, m/s).
        t: Time, s.
        road_times: Times at which the road is sampled, s (increasing).
        road_heights: Road heights at those times, m.
        force_fraction: Actuator force over the force limit, in [-1, 1]; drawn as a bar.
    """
    img = np.empty((HEIGHT, WIDTH, 3), dtype=np.uint8)
    img[:] = SKY
    cx = WIDTH / 2.0
    # Road: x maps to time, the car at t in the middle.
    xs = np.arange(WIDTH)
    times = t + (xs - cx) / cx * WINDOW_S
    z = np.interp(times, road_times, road_heights)
    top = np.clip(np.round(GROUND_Y - SCALE * z), 0, HEIGHT).astype(int)
    rows = np.arange(HEIGHT)[:, None]
    img[rows >= top[None, :]] = ROAD
    z_s, _, z_u, _ = (float(v) for v in np.nan_to_num(np.asarray(state, dtype=np.float64)))
    wheel_y = GROUND_Y - WHEEL_R - SCALE * z_u
    body_bottom = wheel_y - WHEEL_TO_BODY - SCALE * (z_s - z_u)
    body_bottom = float(np.clip(body_bottom, -HEIGHT, 2 * HEIGHT))
    wheel_y = float(np.clip(wheel_y, -HEIGHT, 2 * HEIGHT))
    # Spring (zigzag) on the left, damper on the right, actuator in the middle.
    sx = cx - 30.0
    n_zig = 8
    ys = np.linspace(wheel_y, body_bottom, 2 * n_zig + 1)
    for i in range(2 * n_zig):
        x_a = sx + (6.0 if i % 2 else -6.0) * (i > 0)
        x_b = sx + (-6.0 if i % 2 else 6.0) * (i + 1 < 2 * n_zig)
        _line(img, (x_a, ys[i]), (x_b, ys[i + 1]), SPRING)
    dx = cx + 30.0
    mid = 0.5 * (wheel_y + body_bottom)
    _line(img, (dx, wheel_y), (dx, mid + 6.0), DAMPER)
    _fill_rect(img, dx - 6, mid - 14, dx + 6, mid + 6, DAMPER)
    _line(img, (dx, mid - 14), (dx, body_bottom), DAMPER)
    _line(img, (cx, wheel_y), (cx, body_bottom), (150, 150, 150))
    _fill_circle(img, cx, wheel_y, WHEEL_R, WHEEL)
    _fill_circle(img, cx, wheel_y, WHEEL_R * 0.4, (160, 160, 165))
    _fill_rect(img, cx - BODY_W / 2, body_bottom - BODY_H, cx + BODY_W / 2, body_bottom, BODY)
    # Force gauge at the top left: green pushes the body up, red pulls it down.
    f = float(np.clip(np.nan_to_num(force_fraction), -1.0, 1.0))
    _fill_rect(img, 10, 10, 110, 18, (220, 220, 220))
    _fill_rect(img, 60, 10, 60 + 50 * f, 18, PUSH if f >= 0 else PULL)
    _fill_rect(img, 59, 8, 61, 20, (80, 80, 80))
    return img
