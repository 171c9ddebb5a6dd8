"""A loop as its characteristic polynomials: the closed loop's, the open loop's at the break, and
the return difference 1 + L = (1 + L(inf)) char_cl/char_ol (matrix determinant lemma).

A loop built from blocks splits into its plant (the first block: single input, strictly proper)
and the controller K (every other block, inputs the plant's outputs y and the break, outputs the
plant's input u and the broken command); each side becomes polynomials once
(``polynomial.transfer``), and the characteristic polynomial of the interconnection is

    char = dP dK - sum_j nK_j nP_j    (det(zI - A) of the loop, u scalar),

with the command wired back to the break inside K (closed) or left open (brk = 0). The loop broken
at the gap sensor instead (ISO 14839-3: an injection d added to the gap measurement every
controller reads, S = (measurement + d)/d) keeps every other path closed; its characteristic
polynomial drops the gap's term from the same sum,

    char_sensor = dP dK_closed - sum_(j != gap) nK_j nP_j,   1 + L_sensor = char / char_sensor,

(L_sensor(inf) = 0: the path through the plant is strictly proper). Any matrix may
carry batch axes: plants and controllers broadcast, so a pair of stacks is a batch of loops.
Polynomials of sampled loops are in the delta variable w = z - 1 (``polynomial``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from levtune.loop import polynomial as poly
from levtune.loop.lti import StateSpace, external_signals, interconnect
from levtune.loop.roots import companion_roots


@dataclass(frozen=True)
class LoopPolynomials:
    """The loops of a batch as polynomials (n+1, *batch), highest power first, in w = z - 1
    (sampled) or s: the closed-loop and open-loop characteristic polynomials (monic), and the
    return difference's value at infinite frequency, 1 + L(inf) (*batch); dt [s] (0: continuous)."""

    closed: np.ndarray
    open: np.ndarray
    scale: np.ndarray
    dt: float
    closed_matrix: np.ndarray | None = None
    """The closed loop's state matrix (*batch, n, n) where the loop was built from its parts: its
    eigenvalues are the poles reported (``closed_poles``)."""
    sensor: "LoopPolynomials | None" = None
    """The same loops broken at the gap sensor (ISO 14839-3's injection point, module docstring),
    where that differs from the break; None: the loop has one feedback path (the gap), so the
    sensitivity at the sensor is the one at the break."""

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.closed.shape[1:]

    def one_plus_loop_gain(self, omega) -> np.ndarray:
        """1 + L at angular frequencies omega [rad/s], broadcast against the batch."""
        point = poly.delta(omega, self.dt)
        return self.scale * poly.evaluate(self.closed, point) / poly.evaluate(self.open, point)

    def stable(self) -> np.ndarray:
        """Whether each loop is stable as run: every root of the closed-loop characteristic
        polynomial strictly inside the unit circle (left half plane when continuous). A root on
        the boundary, to the last bit of the Routh array, counts as unstable; so does a loop whose
        polynomial is not finite (a sampled pole overflowing float64)."""
        return poly.schur_stable(self.closed, self.dt)

    def closed_poles(self) -> np.ndarray:
        """The closed-loop poles (*batch, n) (z-plane when sampled), where poles are reported
        (damping, pole tables): eigenvalues of the closed loop's state matrix, or without one the
        roots of ``closed`` (companion-matrix eigenvalues)."""
        if self.closed_matrix is not None:
            return np.linalg.eigvals(self.closed_matrix) if self.closed_matrix.shape[-1] else \
                np.zeros(self.closed_matrix.shape[:-1], complex)
        return companion_roots(self.closed) + (1.0 if self.dt else 0.0)

    def open_poles(self) -> np.ndarray:
        """The open-loop poles (*batch, n) (z-plane when sampled)."""
        return companion_roots(self.open) + (1.0 if self.dt else 0.0)

    def take(self, index) -> "LoopPolynomials":
        """The loops at ``index`` of the (flattened) batch."""
        flat = self.closed.reshape(self.closed.shape[0], -1)
        matrix = None
        if self.closed_matrix is not None:
            n = self.closed_matrix.shape[-1]
            matrix = np.broadcast_to(self.closed_matrix, self.batch_shape + (n, n)).reshape(-1, n, n)[index]
        return LoopPolynomials(flat[:, index], self.open.reshape(flat.shape)[:, index],
                               np.broadcast_to(self.scale, self.batch_shape).reshape(-1)[index], self.dt, matrix,
                               self.sensor.take(index) if self.sensor is not None else None)

    def at_sensor(self) -> "LoopPolynomials":
        """The loops broken at the gap sensor (``sensor``, or these loops where that is None)."""
        return self.sensor if self.sensor is not None else self


def split(blocks, wiring, command: str, consumer: str = "apply.in"):
    """Model (c)'s blocks as (plant, K): the plant (blocks[0]) and the other blocks as one
    StateSpace K with inputs [the plant's outputs..., "brk"] and outputs [the plant's inputs...,
    the command], the loop broken where ``consumer`` reads ``command``, references held at zero."""
    plant = blocks[0]
    opened = dict(wiring)
    opened[consumer] = [(1.0, "brk")]
    rest = blocks[1:]
    outputs, combine = [], []
    for name in plant.inputs:
        feeds = opened.get(name, [(1.0, name)])
        combine.append(feeds)
        outputs += [signal for _, signal in feeds]
    inputs = list(plant.outputs) + ["brk"]
    inputs += [s for s in external_signals(rest, opened) if s not in inputs]
    K = interconnect(rest, opened, inputs, [*outputs, command])
    # the plant's inputs as the wired sums of the signals that feed them
    mix = np.zeros((len(plant.inputs) + 1, len(outputs) + 1))
    start = 0
    for i, feeds in enumerate(combine):
        mix[i, start:start + len(feeds)] = [g for g, _ in feeds]
        start += len(feeds)
    mix[-1, -1] = 1.0
    width = len(plant.outputs) + 1
    return plant, StateSpace(K.A, K.B[..., :width], mix @ K.C, (mix @ K.D)[..., :width], K.dt)


def pair_polynomials(P: StateSpace, K: StateSpace, closed_only: bool = False) -> LoopPolynomials:
    """The loop of plant P (single input u, strictly proper, outputs y) with controller K (inputs
    [y, brk], outputs [u, command]; ``split``), batch shapes broadcast: the characteristic
    polynomials with the break closed (command fed to brk) and open (brk = 0; with
    ``closed_only`` left NaN, for a verdict); and, where P has a "gap" output and another one
    K reads, the loop broken at the gap sensor (``LoopPolynomials.sensor``, module docstring)."""
    shift = np.eye(P.n_states) if P.dt else 0.0
    d_plant, n_plant = poly.transfer(P.A - shift, P.B, P.C, np.zeros(P.C.shape[:-1] + (1,)))
    n_plant = n_plant[..., :, 0]  # (., p): u -> y_j
    p = P.C.shape[-2]
    # K closed (brk = command): A + B_b (1 - D_zb)^-1 C_z ...; and broken (brk = 0): y -> u
    A, B, C, D = K.A, K.B, K.C, K.D
    b_brk, c_cmd, d_cmd_brk = B[..., :, p:p + 1], C[..., 1:2, :], D[..., 1:2, p:p + 1]
    gain = 1.0 / (1.0 - d_cmd_brk)
    closed = (A + b_brk * gain @ c_cmd, B[..., :, :p] + b_brk * gain @ D[..., 1:2, :p],
              C[..., :1, :] + D[..., :1, p:p + 1] * gain @ c_cmd,
              D[..., :1, :p] + D[..., :1, p:p + 1] * gain @ D[..., 1:2, :p])
    opened = (A, B[..., :, :p], C[..., :1, :], D[..., :1, :p])
    matrix = None if closed_only else closed_matrix(P, closed)
    shift_k = np.eye(K.n_states) if K.dt else 0.0
    gap = P.outputs.index("gap") if "gap" in P.outputs and p > 1 and not closed_only else None
    chars, at_sensor = [], None
    for Ak, Bk, Ck, Dk in ((closed,) if closed_only else (closed, opened)):
        d_ctrl, n_ctrl = poly.transfer(Ak - shift_k, Bk, Ck, Dk)
        for skip in ((None, gap) if gap is not None and at_sensor is None else (None,)):
            # skip = gap: the closed K with the gap's path alone open (the first pass is K closed)
            char = poly.multiply(d_plant, d_ctrl)
            for j in range(p):
                if j != skip:
                    poly.multiply_add(char, n_ctrl[..., 0, j], n_plant[..., j], sign=-1.0)
            if skip is None:
                chars.append(char)
            else:
                at_sensor = char
    if closed_only:
        chars.append(np.full_like(chars[0], np.nan))
    # 1 + L(inf): the plant is strictly proper, so L(inf) = -(brk -> command feedthrough)
    scale = 1.0 - d_cmd_brk[..., 0, 0]
    sensor = None
    if at_sensor is not None:
        sensor = LoopPolynomials(chars[0], at_sensor, np.ones(chars[0].shape[1:]), P.dt)
    return LoopPolynomials(chars[0], chars[1], np.asarray(scale), P.dt, matrix, sensor)


def closed_matrix(P: StateSpace, K) -> np.ndarray:
    """The state matrix of plant P (strictly proper, input u) closed by the controller K =
    (A, B, C, D) from y to u: [[A_P + B_P D C_P, B_P C], [B C_P, A]], plant states first."""
    Ak, Bk, Ck, Dk = K
    batch = np.broadcast_shapes(P.A.shape[:-2], Ak.shape[:-2])
    top = np.concatenate([np.broadcast_to(P.A + P.B @ Dk @ P.C, batch + P.A.shape[-2:]),
                          np.broadcast_to(P.B @ Ck, batch + (P.n_states, Ak.shape[-1]))], axis=-1)
    bottom = np.concatenate([np.broadcast_to(Bk @ P.C, batch + (Ak.shape[-1], P.n_states)),
                             np.broadcast_to(Ak, batch + Ak.shape[-2:])], axis=-1)
    return np.concatenate([top, bottom], axis=-2)


def siso_polynomials(loop: StateSpace) -> LoopPolynomials:
    """The polynomials of a loop gain given as a SISO state space L = C (pI - A)^-1 B + D: the
    open loop's poles (eigenvalues of A) and the closed loop's (of A - B C/(1 + D), the
    determinant lemma), each expanded as prod (p - r_i) (in w = z - 1 when sampled). Eigenvalues
    are backward stable whatever the spread of the poles, where the traces of Faddeev-LeVerrier
    cancel; the cost is that of one loop, for one-point analyses."""
    A, B, C, D = loop.A, loop.B[..., :, :1], loop.C[..., :1, :], loop.D[..., 0, 0]
    scale = 1.0 + D
    closed = np.linalg.eigvals(A - (B @ C) / scale[..., None, None]) if loop.n_states else np.zeros(A.shape[:-1], complex)
    opened = np.linalg.eigvals(A) if loop.n_states else np.zeros(A.shape[:-1], complex)
    shift = 1.0 if loop.dt else 0.0
    return LoopPolynomials(poly.from_roots(closed - shift), poly.from_roots(opened - shift), np.asarray(scale), loop.dt)


def ratio_polynomials(num, den, dt: float = 0.0) -> LoopPolynomials:
    """The polynomials of L = num/den (highest power first; in s, or in w when sampled)."""
    num, den = np.asarray(num, float), np.asarray(den, float)
    num = np.concatenate([np.zeros(len(den) - len(num)), num])
    closed = den + num
    return LoopPolynomials((closed / closed[0])[:, None], (den / den[0])[:, None],
                           np.array([closed[0] / den[0]]), dt)
