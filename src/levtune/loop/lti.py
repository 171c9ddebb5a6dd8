"""Small numpy state-space toolkit: blocks, interconnection, discretisation, frequency response.

Every system may carry leading batch dimensions, as ``numpy.linalg`` takes stacks: A (..., n, n),
B (..., n, m), C (..., p, n), D (..., p, m), one system per index of the batch (a gain axis, a
plant axis, controllers x plants). Blocks of different batch shapes broadcast when they are
interconnected. One system is the batch shape (). The sample time is shared by the whole batch.

python-control does all of this too, but costs ~1 s to import; levtune's fast commands use these
few functions and the tests cross-check them against python-control.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class StateSpace:
    """x' = A x + B u, y = C x + D u; ``dt`` = 0 for continuous time, else the sample period [s].

    ``inputs`` and ``outputs`` name the signals (used by ``interconnect``).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float = 0.0
    inputs: tuple[str, ...] = field(default=())
    outputs: tuple[str, ...] = field(default=())

    @property
    def n_states(self) -> int:
        return self.A.shape[-1]

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """The leading batch dimensions shared by the matrices (() for one system)."""
        return np.broadcast_shapes(self.A.shape[:-2], self.B.shape[:-2], self.C.shape[:-2], self.D.shape[:-2])

    def named(self, inputs, outputs) -> "StateSpace":
        """The same system with new signal names."""
        return StateSpace(self.A, self.B, self.C, self.D, self.dt, tuple(inputs), tuple(outputs))

    def poles(self) -> np.ndarray:
        """Eigenvalues of A (z-plane for discrete systems)."""
        return np.linalg.eigvals(self.A) if self.n_states else np.zeros(0, complex)


def ss(A, B, C, D, dt=0.0, inputs=(), outputs=()) -> StateSpace:
    """Build a StateSpace from array-likes, shaping empty state dimensions correctly.

    A matrix is an array (..., rows, cols) or nested rows whose entries are numbers or arrays of
    parameters: the entries broadcast to one batch shape (``matrix``).
    """
    D = matrix(D)
    if D.ndim < 2:
        D = D.reshape((1,) * (2 - D.ndim) + D.shape)
    n_out, n_in = D.shape[-2:]
    A = matrix(A)
    n = A.shape[-1] if A.ndim >= 2 else int(round(np.sqrt(np.size(A))))
    A = A.reshape(A.shape[:-2] + (n, n)) if A.ndim >= 2 else A.reshape(n, n)
    B, C = matrix(B), matrix(C)
    B = B.reshape(B.shape[:-2] + (n, n_in)) if B.ndim >= 2 else B.reshape(n, n_in)
    C = C.reshape(C.shape[:-2] + (n_out, n)) if C.ndim >= 2 else C.reshape(n_out, n)
    return StateSpace(A, B, C, D, float(dt), tuple(inputs), tuple(outputs))


def matrix(rows) -> np.ndarray:
    """A float array from an array, or from nested rows whose entries may be arrays of one
    broadcastable batch shape: then (*batch, rows, cols), entry [i][j] at [..., i, j]."""
    if isinstance(rows, np.ndarray) or not isinstance(rows, (list, tuple)) or not rows:
        return np.asarray(rows, dtype=float)
    entries = [[np.asarray(e, dtype=float) for e in row] if isinstance(row, (list, tuple))
               else [np.asarray(row, dtype=float)] for row in rows]
    if all(e.ndim == 0 for row in entries for e in row):
        return np.asarray(rows, dtype=float)
    batch = np.broadcast_shapes(*(e.shape for row in entries for e in row))
    out = np.empty(batch + (len(entries), max(len(row) for row in entries)))
    for i, row in enumerate(entries):
        for j, e in enumerate(row):
            out[..., i, j] = e
    return out


def unit_delay(dt, inputs, outputs) -> StateSpace:
    """One sample of delay y[k] = u[k-1] (the computation delay of a sampled controller)."""
    return ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], dt, inputs, outputs)


def interconnect(blocks, wiring, inputs, outputs) -> StateSpace:
    """Connect named blocks into one system (all blocks share one ``dt``).

    wiring: {block input name: [(gain, signal), ...]} where signal is a block output or an
    external input; an unlisted block input is the external input of the same name.
    outputs: names of block outputs, block inputs or external inputs.
    Algebraic loops are solved exactly (I - D W) y = C x + D E r; they must be well posed.
    """
    dts = {b.dt for b in blocks}
    if len(dts) != 1:
        raise ValueError(f"blocks mix sample times {sorted(dts)}")
    A = _block_diag([b.A for b in blocks])
    B = _block_diag([b.B for b in blocks])
    C = _block_diag([b.C for b in blocks])
    D = _block_diag([b.D for b in blocks])
    u_names = [n for b in blocks for n in b.inputs]
    y_names = [n for b in blocks for n in b.outputs]
    y_index = {n: i for i, n in enumerate(y_names)}
    r_index = {n: i for i, n in enumerate(inputs)}
    W = np.zeros((len(u_names), len(y_names)))
    E = np.zeros((len(u_names), len(inputs)))
    for row, name in enumerate(u_names):
        for gain, signal in wiring.get(name, [(1.0, name)]):
            if signal in y_index:
                W[row, y_index[signal]] += gain
            elif signal in r_index:
                E[row, r_index[signal]] += gain
            else:
                raise KeyError(f"signal {signal!r} (feeding {name!r}) is neither an output nor an input")
    M = np.linalg.inv(np.eye(len(y_names)) - D @ W)
    Y_x, Y_r = M @ C, M @ D @ E  # block outputs as functions of state and external inputs
    U_x, U_r = W @ Y_x, W @ Y_r + E  # block inputs likewise
    n = A.shape[-1]
    batch = np.broadcast_shapes(A.shape[:-2], Y_x.shape[:-2], Y_r.shape[:-2])
    u_index = {name: i for i, name in enumerate(u_names)}
    # every candidate output row: block outputs, block inputs, then the external inputs themselves
    rows_x = np.concatenate([np.broadcast_to(Y_x, batch + Y_x.shape[-2:]), np.broadcast_to(U_x, batch + U_x.shape[-2:]),
                             np.zeros(batch + (len(inputs), n))], axis=-2)
    rows_r = np.concatenate([np.broadcast_to(Y_r, batch + Y_r.shape[-2:]), np.broadcast_to(U_r, batch + U_r.shape[-2:]),
                             np.broadcast_to(np.eye(len(inputs)), batch + (len(inputs),) * 2)], axis=-2)
    pick = [y_index[name] if name in y_index else
            len(y_names) + u_index[name] if name in u_index else
            len(y_names) + len(u_names) + r_index[name] for name in outputs]
    return StateSpace(
        A + B @ U_x, B @ U_r, rows_x[..., pick, :], rows_r[..., pick, :], dts.pop(), tuple(inputs), tuple(outputs),
    )


def external_signals(blocks, wiring) -> list[str]:
    """The signals ``wiring`` feeds into ``blocks`` that no block produces (the external inputs
    ``interconnect`` needs), sorted."""
    produced = {name for b in blocks for name in b.outputs}
    return sorted({sig for feeds in wiring.values() for _, sig in feeds} - produced)


def _block_diag(mats) -> np.ndarray:
    """The block-diagonal matrix of ``mats`` (each (..., r, c)), their batch shapes broadcast."""
    batch = np.broadcast_shapes(*(m.shape[:-2] for m in mats))
    rows = sum(m.shape[-2] for m in mats)
    cols = sum(m.shape[-1] for m in mats)
    out = np.zeros(batch + (rows, cols))
    r = c = 0
    for m in mats:
        out[..., r:r + m.shape[-2], c:c + m.shape[-1]] = m
        r, c = r + m.shape[-2], c + m.shape[-1]
    return out


def c2d(sys: StateSpace, dt: float, method: str = "zoh") -> StateSpace:
    """Discretise a continuous system at period ``dt`` [s].

    "zoh": exact zero-order hold, exp([[A, B], [0, 0]] dt) (``expm``);
    "tustin": bilinear s = (2/T)(z - 1)/(z + 1); "backward-euler": s = (z - 1)/(T z).
    """
    n, m = sys.B.shape[-2:]
    if method == "zoh":
        block = np.zeros(np.broadcast_shapes(sys.A.shape[:-2], sys.B.shape[:-2]) + (n + m, n + m))
        block[..., :n, :n], block[..., :n, n:] = sys.A * dt, sys.B * dt
        phi = expm(block)
        return StateSpace(phi[..., :n, :n], phi[..., :n, n:], sys.C, sys.D, dt, sys.inputs, sys.outputs)
    if method == "tustin":
        P = np.linalg.inv(np.eye(n) - sys.A * dt / 2)
        return StateSpace(
            P @ (np.eye(n) + sys.A * dt / 2), P @ sys.B * dt, sys.C @ P,
            sys.D + sys.C @ P @ sys.B * dt / 2, dt, sys.inputs, sys.outputs,
        )
    if method == "backward-euler":
        P = np.linalg.inv(np.eye(n) - sys.A * dt)
        return StateSpace(P, P @ sys.B * dt, sys.C @ P, sys.D + sys.C @ P @ sys.B * dt, dt,
                          sys.inputs, sys.outputs)
    raise ValueError(f"unknown discretisation method {method!r}: use zoh, tustin or backward-euler")


def lift(sys: StateSpace, factor: int, inputs_held=True) -> StateSpace:
    """The same discrete system seen every ``factor`` samples, inputs held over the whole period.

    x[k+M] = A^M x[k] + sum_{j<M} A^j B u; outputs sampled at the slow instants (D kept).
    A^M and the sum by repeated squaring (2 log2 M products, not M): with P_k = A^k and
    S_k = sum_{j<k} A^j, P_{2k} = P_k^2, S_{2k} = S_k + P_k S_k and S_{k+1} = I + A S_k.
    """
    n = sys.n_states
    P, S = np.eye(n), np.zeros((n, n))  # P_k, S_k for k = the bits of factor read so far
    for bit in bin(int(factor))[2:]:
        P, S = P @ P, S + P @ S
        if bit == "1":
            P, S = sys.A @ P, np.eye(n) + sys.A @ S
    return StateSpace(P, S @ sys.B, sys.C, sys.D, sys.dt * factor, sys.inputs, sys.outputs)


def frequency_response(sys: StateSpace, omega, output=0, input=0) -> np.ndarray:
    """Complex response of one channel at angular frequencies ``omega`` [rad/s].

    Continuous: C (jw I - A)^-1 B + D; discrete: the same at z = exp(j w dt).
    """
    return frequency_response_function(sys, output, input)(omega)


def frequency_response_function(sys: StateSpace, output=0, input=0):
    """``omega -> frequency_response(sys, omega, output, input)`` with the work done once.

    Modal form where A = V diag(lambda) V^-1 is well conditioned (one division per mode and
    frequency); batched dense solves of (pI - A) x = b where it is not (defective A, such as the
    chained integrators of a PID fed by the zero-current loop).
    """
    n = sys.n_states
    d = sys.D[output, input]
    b, c = sys.B[:, input], sys.C[output]
    if n == 0:
        return lambda omega: np.full(np.shape(omega), d, dtype=complex)
    modes, vectors = np.linalg.eig(sys.A)
    modal = np.linalg.cond(vectors) < _MODAL_CONDITION_LIMIT
    if modal:
        residues = (c @ vectors) * np.linalg.solve(vectors, b)

    def response(omega) -> np.ndarray:
        omega = np.asarray(omega, dtype=float)
        point = (np.exp(1j * omega * sys.dt) if sys.dt else 1j * omega).ravel()
        if modal:
            values = (residues / (point[:, None] - modes)).sum(axis=1)
        else:
            mats = point[:, None, None] * np.eye(n) - sys.A
            values = np.linalg.solve(mats, np.broadcast_to(b, (point.size, n))[..., None])[..., 0] @ c
        return (values + d).reshape(omega.shape)

    return response


_MODAL_CONDITION_LIMIT = 1e8
"""Eigenvector condition number up to which the modal form is used: its relative error grows
like cond(V) * eps, so 1e8 keeps responses to about 1e-8."""

# Pade(13) coefficients and the scaling threshold of Higham (2005), "The scaling and squaring
# method for the matrix exponential revisited", SIAM J. Matrix Anal. Appl. 26(4), Table 2.1.
# The coefficients are divided by b_0, so that V = I + ...: exact for nilpotent blocks such as a
# sampled integrator (exp of [[0, b], [0, 0]] is exactly [[1, b], [0, 1]]).
_PADE13 = tuple(c / 64764752532480000.0 for c in (
    64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
    129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
    40840800.0, 960960.0, 16380.0, 182.0, 1.0))
_THETA13 = 5.371920351148152


def expm(A) -> np.ndarray:
    """Matrix exponential by scaling and squaring with the [13/13] Pade approximant (Higham 2005),
    of one matrix (n, n) or of each of a stack (..., n, n), scaled by the largest 1-norm of the
    stack (a whole batch of plants is sampled at once).

    numpy only: scipy.linalg.expm does the same, but importing scipy.linalg costs ~0.15 s on the
    design path, against microseconds for the small matrices of a zero-order hold. The tests
    compare the two.
    """
    A = np.asarray(A, dtype=float)
    norm = float(np.max(np.abs(A).sum(axis=-2))) if A.size else 0.0  # the 1-norm (largest of a stack)
    squarings = max(0, int(np.ceil(np.log2(norm / _THETA13)))) if norm > _THETA13 else 0
    A = A / 2.0**squarings
    b = _PADE13
    eye = np.eye(A.shape[-1])
    A2 = A @ A
    A4 = A2 @ A2
    A6 = A4 @ A2
    U = A @ (A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2) + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * eye)
    V = A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2) + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * eye
    result = np.linalg.solve(V - U, V + U)
    for _ in range(squarings):
        result = result @ result
    return result


def step_states(A, b, samples: int) -> np.ndarray:
    """States x[0..samples-1] of x[k+1] = A x[k] + b from x[0] = 0 (a unit step), as columns
    (n_states, samples). By doubling, x[m + i] = x[m] + A^m x[i]: log2(samples) matrix products
    instead of a Python loop over the samples."""
    A, b = np.asarray(A, dtype=float), np.asarray(b, dtype=float)
    states = np.zeros((A.shape[0], max(samples, 0)))
    known, power = 1, A  # states[:, :known] are final; power = A^known
    while known < samples:
        start = A @ states[:, known - 1] + b
        count = min(known, samples - known)
        states[:, known:known + count] = start[:, None] + power @ states[:, :count]
        known += count
        power = power @ power
    return states


def free_states(A, x0, samples: int) -> np.ndarray:
    """States x[0..samples-1] of x[k+1] = A x[k] from x[0] = x0, as columns (n_states, samples),
    by the doubling of :func:`step_states` (x[m + i] = A^m x[i])."""
    A = np.asarray(A, dtype=float)
    states = np.zeros((A.shape[0], max(samples, 0)))
    if samples <= 0:
        return states
    states[:, 0] = x0
    known, power = 1, A
    while known < samples:
        count = min(known, samples - known)
        states[:, known:known + count] = power @ states[:, :count]
        known += count
        power = power @ power
    return states


def poles_to_s(poles, dt: float) -> np.ndarray:
    """Map poles to the s-plane: identity for continuous, ln(z)/dt for discrete [rad/s]."""
    poles = np.asarray(poles, dtype=complex)
    if not dt:
        return poles
    s = np.empty_like(poles)
    with np.errstate(divide="ignore"):  # ln z = ln|z| + j arg z (numpy's complex log, 3x slower)
        s.real = np.log(np.abs(poles)) / dt
    s.imag = np.arctan2(poles.imag, poles.real) / dt
    return s


def is_stable(poles, dt: float, margin: float = 0.0) -> bool:
    """All poles strictly inside the stability region (Re s < 0, or |z| < 1)."""
    poles = np.asarray(poles)
    if dt:
        return bool(np.all(np.abs(poles) < 1.0 - margin))
    return bool(np.all(poles.real < -margin))
