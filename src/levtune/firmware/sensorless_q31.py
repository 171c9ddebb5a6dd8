"""The sensorless estimator of the integer headers (``export-header --fixed q15|q31``).

Per ADC sample, the work of parts without an FPU is integer: the current arrives as the header's
q (value = q 2^E_A), each window sums d = q - q_ref and v d exactly in int64 (v = 2 j - (N - 1));
if the longest window could overflow int64, each d first drops ``sum_shift`` bits (rounded half
away from zero). Once per PWM period the exact sums are converted to float32 and the float32
estimator of levtune.firmware.sensorless finishes the period (software float without an FPU:
tens of operations a period against thousands of samples). The duty is the header's Q(b-1).
:class:`IntEstimator` is the bit-exact Python reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from levtune.firmware.fixedpoint import FORMATS, quantity_exponents, rshift_round
from levtune.firmware.sensorless import Estimator, Plan, f32, plan


@dataclass(frozen=True)
class FixedPlan:
    """The float plan plus the integer scaling: fmt, current_exp E_A and gap_exp E_m (the header's
    quantity exponents), sum_shift [bits], duty_bits b - 1 (duty = q 2^-(b-1)), gap_q_max."""

    plan: Plan
    fmt: str
    current_exp: int
    gap_exp: int
    sum_shift: int
    duty_bits: int
    gap_q_max: np.float32


def fixed_plan(config, fmt: str) -> FixedPlan:
    """The integer estimator's plan for ``config`` in ``fmt`` ("q15" or "q31")."""
    p = plan(config)
    bits = FORMATS[fmt][0]
    exps = quantity_exponents(SimpleNamespace(config=config), fmt)
    longest = max(p.samples - p.blanking, 2)
    # |d| < 2^bits (a difference of two q), sum |v| <= longest^2 / 2: keep the sums below 2^62
    needed = bits + math.ceil(math.log2(longest * longest / 2.0))
    return FixedPlan(plan=p, fmt=fmt, current_exp=exps["A"], gap_exp=exps["m"], sum_shift=max(0, needed - 62),
                     duty_bits=bits - 1, gap_q_max=f32((1 << (bits - 1)) - 1 if bits < 24 else 2147483520.0))


def _to_f32(value: int) -> np.float32:
    """(float) of an int64, as C converts it (one correctly rounded step)."""
    return np.float32(np.array([value], dtype=np.int64).astype(np.float32)[0])


class IntEstimator(Estimator):
    """The integer header's estimator in Python ints and numpy float32 (module docstring)."""

    def __init__(self, f: FixedPlan):
        self.f = f
        self.ref_q, self.sum_dq, self.sum_vdq = [0, 0], [0, 0], [0, 0]
        super().__init__(f.plan)

    def begin_period_q(self, duty: int) -> int:
        """The Q(b-1) duty applied this period (a half on a resistance cycle)."""
        self.begin_period(np.float32(np.int32(duty)) * f32(2.0 ** -self.f.duty_bits))
        self.ref_q, self.sum_dq, self.sum_vdq = [0, 0], [0, 0], [0, 0]
        if self.r_cycle:
            return 1 << (self.f.duty_bits - 1)
        return max(int(duty), 0)

    def samples_q(self, current_q) -> None:
        """The period's integer samples (q of the header's current scaling)."""
        q = np.asarray(current_q, dtype=np.int64)
        p = self.p
        if q.shape != (p.samples,):
            raise ValueError(f"a period has {p.samples} samples, got {q.shape}")
        for w, (start, n) in enumerate(zip((p.blanking, self.edge + p.blanking), self.n)):
            if n == 0:
                continue
            window = q[start:start + n]
            self.ref_q[w] = int(window[0])
            d = [rshift_round(int(v) - self.ref_q[w], self.f.sum_shift) for v in window] if self.f.sum_shift \
                else (window - window[0]).tolist()
            self.sum_dq[w] = sum(d)
            self.sum_vdq[w] = sum((2 * j - (n - 1)) * dj for j, dj in enumerate(d))

    def end_period(self):
        lsb, lsb_sum = f32(2.0 ** self.f.current_exp), f32(2.0 ** (self.f.current_exp + self.f.sum_shift))
        for w in range(2):
            self.ref[w] = np.float32(np.int32(self.ref_q[w])) * lsb
            self.sum_d[w] = _to_f32(self.sum_dq[w]) * lsb_sum
            self.sum_vd[w] = _to_f32(self.sum_vdq[w]) * lsb_sum
        return super().end_period()

    def gap_q(self) -> int:
        """The gap estimate as q of the header's gap scaling, rounded half away from zero."""
        top = self.f.gap_q_max
        v = self.gap * f32(2.0 ** -self.f.gap_exp)
        if not v < top:
            v = top
        elif v < -top:
            v = -top
        return int(v + f32(0.5) if v >= f32(0.0) else v - f32(0.5))
