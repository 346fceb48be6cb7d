"""Drawing of the wearer's leg inside the exoskeleton, for the environments' ``render()``.

A side view, the wearer walking to the right (flexion is forward)::

           ║  frame            hip fixed to the frame; pelvis drawn as a block
          [█]●  hip motor
           ╲╲     thick skin-coloured limbs: the wearer (q_h)
            ╲╲▭   thin blue bars: the exoskeleton (q_e); ▭ a cuff, its strap a short line
             ●  knee motor      from the exoskeleton's cuff point to the wearer's
             ││   dashed grey: the reference the inner loop tracks (q_r = q_d + Δq)
             ││
             ▁▁ foot
    hip  [    ■■■■|      ]    bars: the sensed interaction torque per joint (±100 N·m full scale)
    knee [      |■■      ]

Only :class:`LegRenderer` is public. pygame is imported when the first frame is drawn, so the
environments work without it until something is rendered.
"""

from __future__ import annotations

import math
import os

import numpy as np
from gymnasium.error import DependencyNotInstalled

BACKGROUND = (246, 244, 239)
FRAME = (150, 150, 150)
SKIN = (226, 184, 150)
SKIN_EDGE = (180, 135, 105)
EXO = (35, 85, 160)
MOTOR = (20, 40, 80)
CUFF = (60, 60, 60)
STRAP = (235, 120, 20)
REFERENCE = (120, 120, 120)
TEXT = (30, 30, 30)
BAR_POS = (200, 70, 60)
BAR_NEG = (60, 110, 200)

#: Full scale of the torque bars (N·m).
TORQUE_FULL_SCALE = 100.0


def _import_pygame():
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError as e:
        raise DependencyNotInstalled(
            "rendering needs pygame: pip install pygame-ce "
            '(or pip install "exo-admittance-toolkit[render]")'
        ) from e
    return pygame


class LegRenderer:
    """Draws one pose; ``mode`` is ``"rgb_array"`` (returns frames) or ``"human"`` (a window).

    ``draw(...)`` takes lengths in metres and angles in radians with the model's convention: q1
    the thigh's angle from the downward vertical (flexion +), q2 the knee's flexion, so the shank
    points along q1 − q2.
    """

    def __init__(self, mode: str, width: int = 480, height: int = 480, fps: float = 100.0):
        if mode not in ("rgb_array", "human"):
            raise ValueError(f"render mode must be 'rgb_array' or 'human', got {mode!r}")
        self.mode, self.width, self.height, self.fps = mode, width, height, fps
        self.scale = 0.62 * height  # pixels per metre: a 0.95 m leg fills most of the height
        self.hip = (0.45 * width, 0.2 * height)
        self._pg = None
        self._surface = None
        self._window = None
        self._clock = None
        self._font = None

    # --- geometry ------------------------------------------------------------------------------
    def _px(self, x, y):
        """World (m; x forward, y up, hip at the origin) to pixel coordinates."""
        return (self.hip[0] + self.scale * x, self.hip[1] - self.scale * y)

    def _joints(self, q, l1, l2):
        """Hip, knee and ankle positions (m) of a leg at angles q."""
        s1, c1 = math.sin(q[0]), math.cos(q[0])
        s12, c12 = math.sin(q[0] - q[1]), math.cos(q[0] - q[1])
        knee = (l1 * s1, -l1 * c1)
        ankle = (knee[0] + l2 * s12, knee[1] - l2 * c12)
        return (0.0, 0.0), knee, ankle

    @staticmethod
    def _along(a, b, r):
        """The point r metres from a towards b, and the unit direction a -> b."""
        dx, dy = b[0] - a[0], b[1] - a[1]
        n = math.hypot(dx, dy) or 1.0
        return (a[0] + r * dx / n, a[1] + r * dy / n), (dx / n, dy / n)

    # --- drawing primitives ----------------------------------------------------------------------
    def _capsule(self, a, b, width, colour):
        pg = self._pg
        pa, pb = self._px(*a), self._px(*b)
        pg.draw.line(self._surface, colour, pa, pb, width)
        for p in (pa, pb):
            pg.draw.circle(self._surface, colour, p, width / 2)

    def _dashed(self, a, b, colour, dashes=9):
        pg = self._pg
        for j in range(dashes):
            t0, t1 = j / dashes, (j + 0.5) / dashes
            p0 = (a[0] + t0 * (b[0] - a[0]), a[1] + t0 * (b[1] - a[1]))
            p1 = (a[0] + t1 * (b[0] - a[0]), a[1] + t1 * (b[1] - a[1]))
            pg.draw.line(self._surface, colour, self._px(*p0), self._px(*p1), 2)

    def _band(self, centre, direction, half_length, half_width, colour):
        """A rectangle centred on ``centre``, long side along ``direction`` (a cuff)."""
        ux, uy = direction
        vx, vy = -uy, ux
        corners = [
            (centre[0] + su * half_length * ux + sv * half_width * vx,
             centre[1] + su * half_length * uy + sv * half_width * vy)
            for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1))
        ]
        self._pg.draw.polygon(self._surface, colour, [self._px(*c) for c in corners])

    def _torque_bar(self, row, label, value):
        """A horizontal bar, centred on zero, for one joint's interaction torque."""
        pg, s = self._pg, self._surface
        x0, w = 0.14 * self.width, 0.66 * self.width
        h = max(8, self.height // 40)
        y = self.height - (2 - row) * 2 * h
        pg.draw.rect(s, (225, 225, 225), (x0, y, w, h))
        frac = max(-1.0, min(1.0, value / TORQUE_FULL_SCALE))
        mid = x0 + w / 2
        if frac >= 0:
            pg.draw.rect(s, BAR_POS, (mid, y, frac * w / 2, h))
        else:
            pg.draw.rect(s, BAR_NEG, (mid + frac * w / 2, y, -frac * w / 2, h))
        pg.draw.line(s, TEXT, (mid, y - 2), (mid, y + h + 1), 1)
        self._text(label, (0.02 * self.width, y - 2))
        self._text(f"{value:+6.1f} N·m", (x0 + w + 8, y - 2))

    def _legend(self):
        x = self.width - 132
        for j, (colour, label) in enumerate(
                ((SKIN, "wearer"), (EXO, "exoskeleton"), (REFERENCE, "reference q_r"),
                 (STRAP, "strap"))):
            y = 8 + 18 * j
            self._pg.draw.rect(self._surface, colour, (x, y + 3, 14, 8))
            self._text(label, (x + 20, y))

    def _text(self, text, pos):
        if self._font is not None:
            self._surface.blit(self._font.render(text, True, TEXT), pos)

    # --- public -------------------------------------------------------------------------------
    def draw(self, *, l1, l2, cuffs, q_wearer, q_exo, q_ref, torque, lines=(), failed=False):
        """Draw one pose and return it: an (H, W, 3) uint8 array in ``"rgb_array"`` mode, None
        in ``"human"`` mode (the window is updated at ``fps``).

        ``cuffs`` = (thigh cuff distance from the hip, shank cuff distance from the knee) in m;
        ``torque`` the (hip, knee) interaction torque to show (N·m); ``lines`` text for the top
        left corner; ``failed`` tints the background (the safety supervisor stopped the run).
        """
        if self._pg is None:
            self._start()
        pg, s = self._pg, self._surface
        s.fill((250, 228, 225) if failed else BACKGROUND)

        # the frame the hip is fixed to, and a pelvis
        top = self._px(0.0, 0.6 / 0.62)
        pg.draw.line(s, FRAME, top, self._px(0.0, 0.0), 6)
        pg.draw.rect(s, SKIN_EDGE, (*self._px(-0.09, 0.09), 0.18 * self.scale, 0.11 * self.scale),
                     border_radius=int(0.03 * self.scale))

        hip, knee_h, ankle_h = self._joints(q_wearer, l1, l2)
        _, knee_e, ankle_e = self._joints(q_exo, l1, l2)
        _, knee_r, ankle_r = self._joints(q_ref, l1, l2)

        # the wearer: thigh, shank, foot (perpendicular to the shank, pointing forward)
        thick = max(4, int(0.075 * self.scale))
        self._capsule(hip, knee_h, thick + 4, SKIN_EDGE)
        self._capsule(knee_h, ankle_h, thick, SKIN_EDGE)
        self._capsule(hip, knee_h, thick, SKIN)
        self._capsule(knee_h, ankle_h, thick - 4, SKIN)
        _, shank_dir = self._along(knee_h, ankle_h, 0.0)
        toe = (ankle_h[0] - 0.16 * shank_dir[1], ankle_h[1] + 0.16 * shank_dir[0])
        heel = (ankle_h[0] + 0.04 * shank_dir[1], ankle_h[1] - 0.04 * shank_dir[0])
        self._capsule(heel, toe, max(3, thick // 2), SKIN_EDGE)

        # the reference the inner loop tracks
        self._dashed(hip, knee_r, REFERENCE)
        self._dashed(knee_r, ankle_r, REFERENCE)

        # cuffs on the wearer's limbs, straps to the exoskeleton's cuff points
        r1, r2 = cuffs
        for (a_h, b_h, a_e, b_e, r) in ((hip, knee_h, hip, knee_e, r1),
                                        (knee_h, ankle_h, knee_e, ankle_e, r2)):
            c_h, d_h = self._along(a_h, b_h, r)
            c_e, _ = self._along(a_e, b_e, r)
            self._band(c_h, d_h, 0.035, 0.045, CUFF)
            pg.draw.line(s, STRAP, self._px(*c_e), self._px(*c_h), 4)
            pg.draw.circle(s, STRAP, self._px(*c_e), 4)

        # the exoskeleton: links and motors
        bar = max(3, int(0.022 * self.scale))
        self._capsule(hip, knee_e, bar, EXO)
        self._capsule(knee_e, ankle_e, bar, EXO)
        for joint in (hip, knee_e):
            pg.draw.circle(s, MOTOR, self._px(*joint), 1.6 * bar + 2)
            pg.draw.circle(s, (200, 210, 230), self._px(*joint), 0.6 * bar)

        self._torque_bar(0, "hip", float(torque[0]))
        self._torque_bar(1, "knee", float(torque[1]))
        for j, line in enumerate(lines):
            self._text(line, (8, 6 + 18 * j))
        self._legend()

        if self.mode == "human":
            self._window.blit(s, (0, 0))
            pg.event.pump()
            pg.display.flip()
            self._clock.tick(self.fps)
            return None
        return np.ascontiguousarray(np.transpose(pg.surfarray.array3d(s), (1, 0, 2)))

    def _start(self):
        pg = _import_pygame()
        self._pg = pg
        if self.mode == "human":
            pg.display.init()
            pg.display.set_caption("exo_env")
            self._window = pg.display.set_mode((self.width, self.height))
            self._clock = pg.time.Clock()
        self._surface = pg.Surface((self.width, self.height))
        try:
            pg.font.init()
            self._font = pg.font.Font(None, 20)
        except Exception:  # no font support in this pygame build: draw without text
            self._font = None

    def close(self):
        if self._pg is not None and self._window is not None:
            self._pg.display.quit()
        self._window = None
        self._surface = None
        self._pg = None
