"""``rgb_array`` frames of one deck, drawn with Pillow (no display needed)."""

from __future__ import annotations

import math

import numpy as np
from PIL import Image, ImageDraw

from embodied_envs.deck.core import FP_AMPLITUDE, FP_DT, FP_OMEGA
from embodied_envs.deck.disturbances import roll_angle
from embodied_envs.deck.layout import AIRCRAFT_BODY, ELEVATOR, ISLAND, SUPPLY, TARGET

_KIND_COLOURS = {
    ISLAND: (60, 60, 70),
    AIRCRAFT_BODY: (110, 130, 160),
    ELEVATOR: (140, 110, 80),
    SUPPLY: (235, 150, 40),
    TARGET: (80, 150, 90),
}
_FLOOR = (185, 188, 192)
_GRID = (165, 168, 172)
_OPEN_REQUEST = (60, 220, 90)
_DYNAMIC = (200, 50, 50)


def _agent_colour(i: int, n: int) -> tuple[int, int, int]:
    hue = i / max(1, n)
    r = 0.5 + 0.5 * math.cos(2 * math.pi * hue)
    g = 0.5 + 0.5 * math.cos(2 * math.pi * (hue - 1 / 3))
    b = 0.5 + 0.5 * math.cos(2 * math.pi * (hue - 2 / 3))
    return int(40 + 200 * r), int(40 + 200 * g), int(40 + 200 * b)


def render_deck(core, b: int = 0, cell: int = 24) -> np.ndarray:
    """Draw deck ``b`` of a :class:`~embodied_envs.deck.core.DeckCore` as an ``(H', W', 3)`` uint8.

    Floor grey, island dark, parked aircraft blue-grey, elevators brown, supply points orange,
    aircraft service points green (bright, with the remaining amount, while a request is open),
    sudden obstacles red, robots as coloured discs with a white load bar; a robot that signalled
    has a yellow ring. A strip at the bottom shows the step and the deck roll.
    """
    lay = core.layout
    h, w = lay.shape
    bar = 18
    img = Image.new("RGB", (w * cell, h * cell + bar), _FLOOR)
    draw = ImageDraw.Draw(img)
    now = int(core.t[b])
    for r in range(h):
        for c in range(w):
            x0, y0 = c * cell, r * cell
            colour = _KIND_COLOURS.get(int(lay.kind[r, c]), _FLOOR)
            if core.dyn[b, r, c]:
                colour = _DYNAMIC
            draw.rectangle([x0, y0, x0 + cell - 1, y0 + cell - 1], fill=colour, outline=_GRID)
    for k, (r, c) in enumerate(lay.target_cells):
        if core.req_active[b, k] and core.req_open[b, k] <= now <= core.req_due[b, k]:
            x0, y0 = c * cell, r * cell
            draw.rectangle([x0 + 2, y0 + 2, x0 + cell - 3, y0 + cell - 3], fill=_OPEN_REQUEST)
            draw.text((x0 + cell // 3, y0 + cell // 5), str(int(core.req_rem[b, k])), fill=(0, 0, 0))
    n = core.num_agents
    cap = core.cfg.capacity
    for i in range(n):
        r, c = int(core.pos[b, i, 0]), int(core.pos[b, i, 1])
        x0, y0 = c * cell, r * cell
        pad = max(2, cell // 8)
        if core.signal[b, i]:
            draw.ellipse([x0, y0, x0 + cell - 1, y0 + cell - 1], outline=(250, 230, 40), width=2)
        draw.ellipse(
            [x0 + pad, y0 + pad, x0 + cell - 1 - pad, y0 + cell - 1 - pad],
            fill=_agent_colour(i, n),
            outline=(20, 20, 20),
        )
        frac = float(core.load[b, i]) / cap
        if frac > 0:
            draw.rectangle(
                [x0 + pad, y0 + cell - pad - 3, x0 + pad + int((cell - 2 * pad) * frac), y0 + cell - pad],
                fill=(255, 255, 255),
            )
    # status strip: step, roll indicator
    y = h * cell
    draw.rectangle([0, y, w * cell, y + bar], fill=(30, 30, 35))
    theta = roll_angle(now, core.fp[FP_AMPLITUDE], core.fp[FP_OMEGA], core.fp[FP_DT])
    draw.text((4, y + 3), f"t={now}  roll={math.degrees(theta):+.1f} deg", fill=(230, 230, 230))
    return np.asarray(img, dtype=np.uint8)
