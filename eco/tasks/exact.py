"""Float64 measurements in torch that equal numpy's to the bit: norms, distances, per-robot sums.

The per-step rewards (``eco.tasks``) are checked bit for bit against numpy reference
implementations of the same formulas (``tests/reference_rewards.py``), so that a reward does not
depend on where it is computed. The arithmetic is float64, in numpy's order. Norms of 2- and
3-vectors are written out as ``sqrt((x0*x0 + x1*x1) + x2*x2)``: this is the sum ``np.linalg.norm``
forms (numpy adds fewer than 8 terms left to right). The square root is ``exact_sqrt``: torch's
own float64 ``sqrt`` (and ``linalg.vector_norm``) on the CPU is off by one ulp on about 1% of
inputs (torch 2.13, AVX2; numpy's and libm's are correctly rounded), so its result is corrected
exactly. Per-robot sums over joints (numpy's ``bincount``, left to right in joint order) are formed
the same way: joints of a robot are gathered into a (R, J_max) table padded with zeros and summed
column by column (x + 0.0 == x exactly).
"""

from __future__ import annotations

import torch

F64 = torch.float64


def _split(a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Veltkamp's split of float64 ``a`` into two 26-bit halves, ``hi + lo == a`` exactly."""
    c = 134217729.0 * a  # 2**27 + 1
    hi = c - (c - a)
    return hi, a - hi


def _square_error(y: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """``y * y - p`` exactly, where ``p = y * y`` rounded (Dekker's product, no FMA needed)."""
    hi, lo = _split(y)
    return ((hi * hi - p) + 2.0 * (hi * lo)) + lo * lo


def _above_midpoint(x: torch.Tensor, y: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Whether sqrt(x) > y + u / 2 (u > 0 the gap from y to its upper neighbour), decided exactly.

    x - (y + u/2)^2 = (x - p) - e - y u - u^2 / 4 with y^2 = p + e exact; every term is an
    integer multiple of u^2 / 4 below 2^57 of them (y is within an ulp of sqrt(x), so x - p is
    exact), so the sum is formed exactly in int64."""
    p = y * y
    e = _square_error(y, p)
    scale = lambda v: (((v / u) / u) * 4.0).to(torch.int64)  # exact: powers of two, integer results
    n = scale(x - p) - scale(e) - ((y / u) * 4.0).to(torch.int64) - 1
    return n > 0


def exact_sqrt(x: torch.Tensor) -> torch.Tensor:
    """The correctly rounded square root of float64 ``x`` >= 0 (what numpy and libm return).

    torch's float64 ``sqrt`` on the CPU is not always correctly rounded (this build's vectorised
    kernel is off by one ulp on about 1% of inputs), so its result y is corrected by one exact
    test against each neighbouring midpoint (``_above_midpoint``). Inputs below 1e-280 (where u^2
    would underflow) or above 1e280, inf and NaN keep torch's result; there exact equality is not
    claimed. Same shape."""
    y = torch.sqrt(x)
    inf = torch.full_like(y, float("inf"))
    up, down = torch.nextafter(y, inf), torch.nextafter(y, -inf)
    safe = (x > 1e-280) & (x < 1e280)
    one = torch.ones_like(y)
    gap_up = torch.where(safe, up - y, one)
    gap_down = torch.where(safe, y - down, one)
    down_safe = torch.where(safe, down, one)
    round_up = safe & _above_midpoint(x, y, gap_up)
    round_down = safe & ~_above_midpoint(x, down_safe, gap_down)
    return torch.where(round_up, up, torch.where(round_down, down, y))


def norm_rows(x: torch.Tensor) -> torch.Tensor:
    """Euclidean norm over the last axis (2 or 3 entries) as ``np.linalg.norm`` forms it: squares
    summed left to right, correctly rounded square root (``exact_sqrt``): (..., k) -> (...)."""
    total = x[..., 0] * x[..., 0]
    for i in range(1, x.shape[-1]):
        total = total + x[..., i] * x[..., i]
    return exact_sqrt(total)


def horizontal_distance(com: torch.Tensor, start: torch.Tensor) -> torch.Tensor:
    """Horizontal distance [m] of ``com`` (R, 3) from ``start`` (R, 3), float64: (R,)."""
    return norm_rows(com[..., :2] - start[..., :2])


def joint_table(joint_robot: torch.Tensor) -> torch.Tensor:
    """The robots' joints as a (R, J_max) table of joint indices in joint order, padded with J
    (one past the last joint: gather from a vector with a trailing 0 to pad with zeros).
    ``joint_robot`` (J,) integer, each robot's joints contiguous and the robots in ascending
    order (the simulation's layout); R = its largest entry + 1."""
    joint_robot = joint_robot.to(torch.int64)
    joints = joint_robot.shape[0]
    if joints and bool((joint_robot[1:] < joint_robot[:-1]).any()):
        raise ValueError("joint_robot must list each robot's joints contiguously, robots in ascending order")
    if joints == 0:
        return torch.zeros(0, 1, dtype=torch.int64, device=joint_robot.device)
    count = torch.bincount(joint_robot)
    start = torch.cumsum(count, 0) - count
    column = torch.arange(int(count.max()), device=joint_robot.device)
    index = start[:, None] + column[None, :]
    return torch.where(column[None, :] < count[:, None], index, joints)
