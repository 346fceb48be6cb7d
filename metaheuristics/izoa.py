"""Improved Zebra Optimization Algorithm (IZOA), the paper's algorithm.

Xu Yiming, Wu Qinmu, "Optimization of lower limb exoskeleton admittance parameters based on
improved zebra algorithm" (基于改进斑马算法的下肢外骨骼导纳参数优化), Intelligent Computer and
Applications 15(4):45-52, 2025, doi:10.20169/j.issn.2095-2163.250406, section 3. Equation
numbers (13)-(23) in the comments are the paper's.
"""

from __future__ import annotations

import math

import numpy as np

from .zoa import ZOA


def levy_sigma(beta: float) -> float:
    """sigma_u of Mantegna's algorithm (eq 15); 0.696575... for beta = 1.5."""
    numerator = math.gamma(1 + beta) * math.sin(math.pi * beta / 2)
    denominator = math.gamma((1 + beta) / 2) * beta * 2 ** ((beta - 1) / 2)
    return (numerator / denominator) ** (1 / beta)


WEIGHT_FORMULAS = ("normalised", "printed")


def adaptive_weight(t: float, T: float, formula: str = "normalised") -> float:
    """w(t) of eq 16 at iteration t of T.

    "printed": the formula as the paper prints it, w = 1 - e^{t/T - 1} / (e - 1), which runs
    from 1 - 1/(e (e - 1)) (about 0.79) at t = 0 to 1 - 1/(e - 1) (about 0.42) at t = T.
    "normalised": w = 1 - (e^{t/T} - 1) / (e - 1), which runs from 1 to 0.
    """
    if formula == "normalised":
        return 1 - (math.exp(t / T) - 1) / (math.e - 1)
    if formula == "printed":
        return 1 - math.exp(t / T - 1) / (math.e - 1)
    raise ValueError(f"eq 16 formula must be one of {', '.join(map(repr, WEIGHT_FORMULAS))}, "
                     f"got {formula!r}")


class IZOA(ZOA):
    """Improved ZOA (Xu & Wu 2025): ZOA with four components, each a switch.

    1. ``tent_init``: Tent-chaotic initial population (section 3.1, eq 13: the map in its
       Bernoulli-shift form, with a random perturbation). One chaotic sequence per dimension,
       z_0 = rand, iterated down the N zebras, z_{k+1} = ((2 z_k) mod 1 + r/N) mod 1, and
       x_k = L + (U - L) z_k for k = 1..N. (Without the r/N term the doubling map collapses to
       0 in float64 within ~54 steps.)
    2. ``levy_foraging``: adaptive weight and Lévy flight in the foraging phase (3.2):
       w(t) = 1 - (e^{t/T} - 1)/(e - 1) (eq 16, as ``weight_formula`` reads it),
       x_P = w x + r (PZ - I w x) (eq 17),
       x_new = x_P + 0.01 (x_max - x_min) s (eq 18), s a Mantegna Lévy step with beta = 1.5
       (eqs 14-15).
    3. ``spiral_defence``: variable spiral + sine-cosine defence (3.3):
       z = e^{k cos(pi (1 - t/T))}, A = e^{z l} cos(2 pi l), l ~ U(-1, 1) (eq 19);
       c1 = 2 (1 - t/T), c2 ~ U[0, 2 pi], c3 ~ U[0, 2];
       S1 (Ps < 0.5): x_new = A x + c3 R sin(c2) (2r - 1)(1 - t/T) x (eq 20);
       S2: x_new = A x + c1 r cos(c2) (A AZ - c3 I x) (eq 21).
    4. ``mutation``: non-uniform mutation of the S2 result (pseudo-code lines 16-19):
       h < 0.5: x + Δ(t, U - x), else x - Δ(t, x - L), Δ(t, y) = y (1 - r^{(1 - t/T)^b})
       (eqs 22-23).

    A component switched off falls back to the ZOA operator it replaces, with ZOA's random
    draws in ZOA's order: with all four off, IZOA gives bit-identical results to ``ZOA`` for
    the same seed and options (the honest baseline for an ablation). Budget, T and greedy
    acceptance are ZOA's: two evaluations per zebra per iteration.

    Options (besides ZOA's ``R``, ``defence_draw`` and ``accept_ties``, which apply here too):

    tent_init, levy_foraging, spiral_defence, mutation : bool, default True
    spiral_k : float, default 1.0
        k of eq 19, not given in the paper. Public variable-spiral codes use 1 or 5; with 5, z
        reaches e^5 = 148 and A about 1e64, so the result relies on clipping to the box.
    spiral_draw : "per_zebra" (default) or "per_dimension"
        How often l, c2 and c3 of eqs 19-21 are drawn; the paper does not say. Default: once per
        zebra, as WOA, whose spiral inspired eq 19, draws l once per whale (A is then one
        spiral factor scaling the whole zebra); "per_dimension" draws them per coordinate, as
        Mirjalili's sine-cosine code draws its r2, r3. On the paper's F4, per dimension IZOA
        falls far behind ZOA, contrary to the paper's Table 2, and per zebra it comes close.
        That is weak evidence for the reading: F4's optimum lies on the box's main diagonal
        (all coordinates equal), along which draws shared by a zebra's coordinates move it;
        with F4's sign flipped in some coordinates, per zebra falls behind ZOA too (a test
        checks that).
    mutation_b : float, default 3.0
        b of eq 23, not given in the paper; 3 as in GAOT (Houck, Joines & Kay 1995).
    mutation_target : "S2" (default), "S1" or "both"
        The pseudo-code mutates the attack (S2) result; the text says S1 in one place.
    weight_formula : "normalised" (default) or "printed"
        Eq 16 as printed, w(t) = 1 - e^{t/T - 1}/(e - 1), runs from about 0.79 to 0.42, while
        the text beside it says w varies within [0, 1], large early and small late. The
        default, w(t) = 1 - (e^{t/T} - 1)/(e - 1), is the printed curve's shape rescaled to
        run from 1 to 0 as the text says; it is the default because it is the one curve that
        spans the range the text states (the ``ablation`` study runs both). Its cost: late
        in a run w is near 0, so eq 17 becomes x_P = r PZ, a pull toward the origin (the
        origin bias that the shifted problems expose). "printed" keeps w above
        0.4, and x_P keeps a share of the zebra's own position.
    levy_beta : float, default 1.5 (eq 15)
    levy_step : float, default 0.01 (eq 18)
    levy_scale : "box" (default) or "position"
        x_max - x_min of eq 18, which the paper calls "the upper and lower bound in x_P": read as
        the search box U - L (the usual scaling of a Lévy step); "position" uses the largest
        minus the smallest component of each zebra's x_P. With "box" IZOA ends behind ZOA on F1
        and F2, contrary to the paper's Table 2; with "position" it reaches the paper's values
        (the ``paper-table2`` and ``izoa-levy-position`` studies; docs/results.md).

    Readings where the paper is silent: r is drawn per zebra and per dimension, Ps and h once
    per zebra (pseudo-code line 10), l, c2, c3 as ``spiral_draw`` says; the mutation acts on
    the S2 point clipped to the box (Δ is a distance to the bound); the phases run herd-wide,
    as in ``ZOA``.
    """

    name = "izoa"
    summary = (
        "Improved ZOA (Xu & Wu 2025): ZOA + Tent init, Levy foraging with adaptive weight, "
        "spiral sine-cosine defence, non-uniform mutation (each a switch)"
    )
    reference = (
        "Xu Yiming, Wu Qinmu, Optimization of lower limb exoskeleton admittance parameters "
        "based on improved zebra algorithm, Intelligent Computer and Applications "
        "15(4):45-52, 2025"
    )
    defaults = {
        **ZOA.defaults,
        "tent_init": True,
        "levy_foraging": True,
        "spiral_defence": True,
        "mutation": True,
        "spiral_k": 1.0,
        "spiral_draw": "per_zebra",
        "mutation_b": 3.0,
        "mutation_target": "S2",
        "levy_beta": 1.5,
        "levy_step": 0.01,
        "levy_scale": "box",
        "weight_formula": "normalised",
    }

    def _check_options(self) -> None:
        super()._check_options()
        for switch in ("tent_init", "levy_foraging", "spiral_defence", "mutation"):
            self._check_flag(switch)
        self._check_number("spiral_k")
        self._check_choice("spiral_draw", ("per_zebra", "per_dimension"))
        self._check_number("mutation_b", low=0.0, strict_low=True)
        self._check_choice("mutation_target", ("S2", "S1", "both"))
        # The Lévy index lies in (0, 2]; at 2, sin(pi) = 0 and the step vanishes.
        self._check_number("levy_beta", low=0.0, high=2.0, strict_low=True)
        self._check_number("levy_step", low=0.0)
        self._check_choice("levy_scale", ("box", "position"))
        self._check_choice("weight_formula", WEIGHT_FORMULAS)
        self._levy_sigma = levy_sigma(self.levy_beta)

    # ------------------------------------------------------------ 3.1 Tent initialisation

    def _initial_population(self) -> np.ndarray:
        if not self.tent_init:
            return super()._initial_population()
        n, m = self.pop_size, self.dim
        z = self.rng.random(m)  # step 1: z_0 = rand(0, 1), one sequence per dimension
        r = self.rng.random((n, m))
        Z = np.empty((n, m))
        for k in range(n):  # a recurrence down the herd (n steps, vectorised over dimensions)
            z = ((2 * z) % 1 + r[k] / n) % 1  # eq 13, wrapped back into [0, 1)
            Z[k] = z
        return self.lower + (self.upper - self.lower) * Z  # step 4: X = L + (U - L) z

    # -------------------------------------------------------------- 3.2 improved foraging

    def _foraging(self, t: int, X: np.ndarray, PZ: np.ndarray) -> np.ndarray:
        if not self.levy_foraging:
            return super()._foraging(t, X, PZ)
        n, m = X.shape
        w = adaptive_weight(t, self.max_iter, self.weight_formula)  # eq 16
        I = (1 + self.rng.random((n, 1))).round()  # eq 9
        r = self.rng.random((n, m))
        X_P = w * X + r * (PZ - I * w * X)  # eq 17
        s = self._levy_step((n, m))  # eqs 14-15
        if self.levy_scale == "box":
            span = self.upper - self.lower
        else:
            span = X_P.max(axis=1, keepdims=True) - X_P.min(axis=1, keepdims=True)
        return X_P + self.levy_step * span * s  # eq 18

    def _levy_step(self, shape: tuple[int, int]) -> np.ndarray:
        """s = u / |v|^(1/beta), u ~ N(0, sigma_u^2), v ~ N(0, 1) (Mantegna; eqs 14-15)."""
        u = self._levy_sigma * self.rng.standard_normal(shape)
        v = self.rng.standard_normal(shape)
        return u / np.abs(v) ** (1 / self.levy_beta)

    # --------------------------------------------------------------- 3.3 improved defence

    def _defence(self, t: int, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.spiral_defence:
            X_new, escape = self._spiral_sine_cosine(t, X)
        else:
            X_new, escape = super()._defence(t, X)
        if self.mutation:
            target = {"S2": ~escape, "S1": escape, "both": np.ones_like(escape)}
            X_new = self._non_uniform_mutation(t, X_new, target[self.mutation_target])
        return X_new, escape

    def _spiral_sine_cosine(self, t: int, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Eqs 19-21. Returns (proposal, S1 mask)."""
        n, m = X.shape
        progress = t / self.max_iter
        Ps, AZ = self._strategy_draws(X)  # pseudo-code line 10
        I = (1 + self.rng.random((n, 1))).round()  # eq 9
        r = self.rng.random((n, m))
        shape = (n, 1) if self.spiral_draw == "per_zebra" else (n, m)
        l = self.rng.uniform(-1.0, 1.0, shape)  # eq 19
        c2 = self.rng.uniform(0.0, 2 * math.pi, shape)
        c3 = self.rng.uniform(0.0, 2.0, shape)
        z = math.exp(self.spiral_k * math.cos(math.pi * (1 - progress)))  # eq 19
        A = np.exp(z * l) * np.cos(2 * math.pi * l)  # eq 19
        c1 = 2 * (1 - progress)
        S1 = A * X + c3 * self.R * np.sin(c2) * (2 * r - 1) * (1 - progress) * X  # eq 20
        S2 = A * X + c1 * r * np.cos(c2) * (A * AZ - c3 * I * X)  # eq 21
        escape = Ps < 0.5  # pseudo-code line 11; shape (n,), or (1,) for the whole herd
        return np.where(escape[:, None], S1, S2), escape

    def _non_uniform_mutation(self, t: int, X: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Eqs 22-23 applied to the rows in ``target``; the others are returned unchanged."""
        n, m = X.shape
        h = self.rng.random((n, 1))  # pseudo-code line 10: one h per zebra
        r = self.rng.random((n, m))
        X = self._clip(X)  # Δ(t, y) moves a feasible point a fraction of its distance y
        shrink = 1 - r ** ((1 - t / self.max_iter) ** self.mutation_b)  # eq 23: Δ = y * shrink
        mutated = np.where(
            h < 0.5,
            X + (self.upper - X) * shrink,  # eq 22, toward the upper bound
            X - (X - self.lower) * shrink,  # eq 22, toward the lower bound
        )
        return np.where(target[:, None], mutated, X)
