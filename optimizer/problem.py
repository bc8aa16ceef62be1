"""One instance of problem P (Eq. (14)): vehicles, candidate links, budgets, priorities, coverage.

Candidate links are the ordered pairs (i → j), i ≠ j, at most ``comm_range_m``
apart. Per link: the sub-channel capacity C_ij (bandwidth W/K), the normalised
distance L_ij = distance / comm_range, and the ratio floor of constraints
(4)-(5), ρ_ij = max(r_min, η s e^{-L_ij}) with s = 1 in the paper's reading and
s = r_max (the codec's top ratio) in the codec-coupled one
(:attr:`CompressionConfig.eta_scale`). A link whose floor is above r_max has no
admissible ratio and is never established.

How a link's compressed rate u = r·d splits into ratio and raw rate
(:meth:`Problem.split`), and the bounds on u that follow:

* **paper** reading: r = ρ and d = min(A_i, u/ρ), the optimum of P_{1-1} that
  P_{1-2} relies on (the most compression (4)-(5) allow); u ≤ min(C, ρ A_i).
* **codec** reading: the sender codes its whole frame, every camera, every
  frame interval, into the link's budget u·T: d = A_i and r = u/A_i, the ratio
  the codec is asked for; ρ A_i ≤ u ≤ min(C, r_max A_i).

In both, a chosen link carries at least one frame per interval at r_min:
u ≥ r_min A_i, the **minimum rate** (a link below it is not a link: the
coverage term would pay for its existence whatever it carries). A link whose
bounds leave no rate, u_hi < u_lo (its channel carries less than the smallest
frame, r_min A_i T bits, in one interval, or in the codec reading less than its
floor ρ A_i T), is **infeasible** (:attr:`Problem.feasible`) and never chosen,
by PACP or a baseline.

Per receiver j (Eq. (16) and (19)):

* φ_j = F_j/β - A_j, the compute headroom of constraint (7);
* E^T_j - τ^c_j ε_j A_j, the energy left for links by constraint (9), which
  (19a) spends at χ_ij = u_ij ε_j τ^c_j + τ^t_j P_t per link.

An :class:`Allocation` is s, u, d, r for every candidate link, the priorities it
was scored with, and its utility (Eq. (13)).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .channel import capacity_mbps, channel_gain_db, frame_success, shadowing_db, snr_db
from .coverage import Coverage
from .perception import Perception, perceive
from .priority import BevMatch
from .scenario import Scenario
from .world import World, generate_world


RATE_EPS = 1e-9  # Mbit/s: a link given less carries nothing and is not established


@dataclass
class Allocation:
    """Decisions for every candidate link and what they are worth.

    ``r`` is NaN where s = 0 (no data, no ratio). ``P`` holds the priorities
    of every candidate link evaluated at this allocation (for an unselected link:
    at its floor ratio ρ_ij and the rate it would get alone).
    """

    scheme: str
    s: np.ndarray  # (M,) bool
    u: np.ndarray  # (M,) Mbit/s, compressed rate r·d
    d: np.ndarray  # (M,) Mbit/s, raw rate
    r: np.ndarray  # (M,) ratio, NaN where s = 0
    P: np.ndarray  # (M,) priority
    quality: float = 0.0  # ω1 Σ P s d
    coverage: float = 0.0  # ω2 Σ_j I(S_j)
    coverage_m2: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (N,) I(S_j)
    iterations: int = 0
    reinitialisations: int = 0
    converged: bool = True
    solver: str = ""
    time_s: float = 0.0
    history: list = field(default_factory=list)  # utility after each iteration

    @property
    def utility(self) -> float:
        return self.quality + self.coverage

    @property
    def throughput(self) -> float:
        """Σ s d in Mbit/s: perception data delivered (raw-equivalent)."""
        return float(self.d[self.s].sum())

    @property
    def air_rate(self) -> float:
        """Σ s u in Mbit/s: compressed bits on the air."""
        return float(self.u[self.s].sum())


@dataclass
class Problem:
    """Arrays of one instance; build with :func:`build_problem`."""

    scn: Scenario
    world: World
    perception: Perception
    # per vehicle (N,)
    A: np.ndarray  # Mbit/s
    cpu_GHz: np.ndarray
    F_over_beta: np.ndarray  # Mbit/s
    E_T: np.ndarray  # J per period
    eps: np.ndarray  # J/Mbit
    tau_c: np.ndarray  # s
    tau_t: np.ndarray  # s
    P_t: np.ndarray  # W
    # per candidate link (M,)
    tx: np.ndarray
    rx: np.ndarray
    distance: np.ndarray  # m
    L: np.ndarray  # distance / comm range
    rho: np.ndarray  # ratio floor max(r_min, η e^{-L})
    ratio_ok: np.ndarray  # bool: rho ≤ r_max
    gain_db: np.ndarray  # 10 log10 h_ij
    snr_db: np.ndarray  # on one sub-channel W/K
    C: np.ndarray  # Mbit/s on one sub-channel
    ub: np.ndarray  # Mbit/s: the most u one link can use (paper: min(C, ρ A_i); codec: min(C, r_max A_i)); 0 if infeasible
    lb: np.ndarray  # Mbit/s: the least u a chosen link carries (paper: r_min A_i; codec: ρ A_i); 0 if infeasible
    u_min: np.ndarray  # Mbit/s: r_min A_i, one frame per interval at r_min (the minimum rate)
    feasible: np.ndarray  # bool: ratio_ok and lb ≤ ub before zeroing (some rate exists)
    bev_match: BevMatch
    coverage: Coverage

    @property
    def codec(self) -> bool:
        """Whether the scenario reads ratios the codec's way (``compression.ratios: codec``)."""
        return self.scn.compression.ratios == "codec"

    def split(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(r, d) of compressed rates ``u`` on every candidate link, in the scenario's reading (module docstring).

        Where u = 0 both are 0 (r is set to NaN by :meth:`evaluate` for unselected links).
        """
        u = np.asarray(u, float)
        A = self.A[self.tx]
        carries = u > 0
        if self.codec:
            return np.where(carries, u / A, 0.0), np.where(carries, A, 0.0)
        return np.where(carries, self.rho, 0.0), np.where(carries, np.minimum(A, u / self.rho), 0.0)

    @property
    def n(self) -> int:
        return int(self.A.size)

    @property
    def m(self) -> int:
        return int(self.tx.size)

    @property
    def K(self) -> int:
        return self.scn.channel.subchannels

    @property
    def phi(self) -> np.ndarray:
        """φ_j = F_j/β - A_j (Mbit/s), the compute headroom of (7)."""
        return self.F_over_beta - self.A

    @property
    def energy_for_links(self) -> np.ndarray:
        """E^T_j - τ^c_j ε_j A_j (J), the right-hand side of (19a)."""
        return self.E_T - self.tau_c * self.eps * self.A

    def chi(self, u: np.ndarray) -> np.ndarray:
        """χ_ij = u_ij ε_j τ^c_j + τ^t_j P_t (J) of (19a), per link."""
        return u * self.eps[self.rx] * self.tau_c[self.rx] + self.tau_t[self.rx] * self.P_t[self.tx]

    def standalone(self) -> tuple[np.ndarray, np.ndarray]:
        """(u, d) each link would carry if it were its receiver's only link.

        u = min(u_hi, min(γ_j, φ_j) for one link) (u_hi the bound of (16a) in the
        scenario's reading, then the receiver's compute (7) and energy (9)
        budgets), and 0 where that is below the link's least rate ``lb``;
        d from :meth:`split`.
        """
        rx = self.rx
        e_room = (self.E_T[rx] - self.tau_t[rx] * self.P_t[self.tx]) / (self.eps[rx] * self.tau_c[rx]) - self.A[rx]
        u = np.clip(np.minimum(self.ub, np.minimum(e_room, self.phi[rx])), 0.0, None)
        u = np.where(self.feasible & (u >= self.lb * (1 - 1e-12)), u, 0.0)
        return u, self.split(u)[1]

    def priorities(self, r: np.ndarray, d: np.ndarray, snr: np.ndarray | None = None) -> np.ndarray:
        """P_ij (Eq. (11)) when link ij sends raw rate d at ratio r over a band of SNR ``snr`` (default: W/K).

        The link quality is q = (1 - PER(SNR)) · d/A_i: the frames that arrive,
        times the share of the sender's data the rate carries. NaN ratios
        (unused links) count as ρ_ij.
        """
        snr = self.snr_db if snr is None else snr
        q = frame_success(snr, self.scn.channel) * np.clip(d / self.A[self.tx], 0.0, 1.0)
        return self.bev_match(np.where(np.isfinite(r), r, self.rho), q)

    def initial_priorities(self) -> np.ndarray:
        """P^(0) of Algorithm 2, line 1: one initial frame per link over an equal share of the bandwidth.

        Every feasible candidate link gets W/M (M links) and sends one frame
        compressed at its floor ratio ρ_ij; the frame is a one-off measurement
        with no deadline, so it arrives whole unless lost (1 - PER at the
        share's SNR).
        """
        ch = self.scn.channel
        share = ch.bandwidth_MHz * 1e6 / max(int(self.feasible.sum()), 1)
        return self.priorities(self.rho, self.A[self.tx], snr_db(self.gain_db, share, ch))

    def evaluate(self, scheme: str, s: np.ndarray, u: np.ndarray, **info) -> Allocation:
        """The :class:`Allocation` for link set ``s`` and compressed rates ``u``, scored by Eq. (13).

        r and d follow from u by :meth:`split`, the same for every scheme.
        """
        s = s & (u > RATE_EPS)
        u = np.where(s, u, 0.0)
        r, d = self.split(u)
        r = np.where(s, r, np.nan)
        _, d_alone = self.standalone()
        P = self.priorities(r, np.where(s, d, d_alone))
        cov = np.array([self.coverage.union_area(j, self.tx[s & (self.rx == j)]) for j in range(self.n)])
        ut = self.scn.utility
        return Allocation(
            scheme=scheme, s=s, u=u, d=d, r=r, P=P,
            quality=float(ut.omega1_per_Mbit_per_s * np.sum(P[s] * d[s])),
            coverage=float(ut.omega2_per_m2 * cov.sum()),
            coverage_m2=cov, **info,
        )


def build_problem(scn: Scenario, seed: int | None = None, world: World | None = None, perception: Perception | None = None) -> Problem:
    """Generates (or reuses) the world and perception for ``seed`` and derives every array of the instance."""
    seed = scn.seed if seed is None else seed
    world = generate_world(scn, seed) if world is None else world
    perception = perceive(scn, world, seed) if perception is None else perception
    n = world.n_vehicles
    ch, cmp, en, cm = scn.channel, scn.compute, scn.energy, scn.compression
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xC0DE]))
    cpu = rng.uniform(cmp.cpu_GHz[0], cmp.cpu_GHz[1], size=n)

    xy = np.stack([world.x[:n], world.y[:n]], axis=-1)
    dist = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    tx, rx = np.nonzero((dist <= ch.comm_range_m) & ~np.eye(n, dtype=bool))
    distance = dist[tx, rx]
    L = distance / ch.comm_range_m
    rho = np.maximum(cm.r_min, cm.eta * cm.eta_scale * np.exp(-L))
    ratio_ok = rho <= cm.r_max
    gain = channel_gain_db(distance, shadowing_db(n, ch.shadowing_std_dB, seed)[tx, rx], ch)
    band = ch.bandwidth_MHz * 1e6 / ch.subchannels
    snr = snr_db(gain, band, ch)
    cap = capacity_mbps(snr, band)
    A = np.full(n, scn.A_Mbit_per_s)
    u_min = cm.r_min * A[tx]
    if cm.ratios == "codec":
        lo, hi = rho * A[tx], np.minimum(cap, cm.r_max * A[tx])
    else:
        lo, hi = u_min, np.minimum(cap, rho * A[tx])
    feasible = ratio_ok & (hi >= lo * (1 - 1e-12))
    ub, lb = np.where(feasible, hi, 0.0), np.where(feasible, lo, 0.0)
    return Problem(
        scn=scn, world=world, perception=perception,
        A=A, cpu_GHz=cpu, F_over_beta=cmp.f_over_beta(cpu),
        E_T=np.full(n, en.threshold_J), eps=np.full(n, en.eps_J_per_Mbit),
        tau_c=np.full(n, en.tau_c_s), tau_t=np.full(n, en.tau_t_s), P_t=np.full(n, ch.tx_power_mW / 1e3),
        tx=tx, rx=rx, distance=distance, L=L, rho=rho, ratio_ok=ratio_ok,
        gain_db=gain, snr_db=snr, C=cap, ub=ub, lb=lb, u_min=u_min, feasible=feasible,
        bev_match=BevMatch(world, perception, tx, rx, cm.blur_m, cm.r_min, cm.r_max),
        coverage=Coverage(perception, tx, rx, n),
    )
