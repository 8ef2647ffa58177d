"""On-line identification of the phase-2 coupling from the measured motion (eq. 27).

The model's 2R reduction (:func:`~.coupling.coupling_constants`) is only as good as the
model: masses off by 20 % scale the coupling a2bar / M_BB by up to 20 % and the one-cycle
effect, which goes with its square, by up to 44 %; link COMs off by 1 cm move its phase
qB_offset by 0.30 rad (median) and up to 1.06 rad.  A scalar gain learnt cycle by cycle
cannot represent a phase, and a big cycle, over which q_B itself turns, does not even
measure a gain.  The passive row, however, is linear in the coupling's coefficients:

    qdd_B = -[t0 qdd_1 + t1 (cos q_B qdd_1 + s sin q_B qd_1^2)
                       + t2 (sin q_B qdd_1 - s cos q_B qd_1^2)] - beta qd_B - c sign(qd_B)

with t0 = a3bar / M_BB, t1 = a2bar cos(qB_offset) / M_BB, t2 = -a2bar sin(qB_offset) / M_BB,
s the axes' sign (geometry, not masses) and c = F_c / M_BB the free joint's Coulomb
deceleration.  Every sample of phase 2 is one equation in (t0, t1, t2, beta, c) -- the
Coulomb column only where the link slides one way over the whole sample (at rest the
friction is whatever holds it, not F_c, so those rows stay out of that fit); the
least-squares estimate with the model as prior is a plain 5 x 5 solve, refreshed at every
decision, and with no significant c it is the 4 x 4 solve over every row.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .coupling import Coupling


@dataclasses.dataclass(frozen=True)
class IdentificationTuning:
    """The identifier's constants, each with its reason."""

    # prior std of t1 and t2, relative to the model's a2bar / M_BB: the model is off by
    # tens of percent and its phase by up to a radian
    prior_coupling: float = 0.5
    # prior std of t0 = a3bar / M_BB: exactly +-1 whenever both axes are vertical, whatever
    # the masses (M_1B = M_BB + a2bar cos), so only a little freedom
    prior_a3: float = 0.02
    # prior std of the free joint's viscous decay [1/s]
    prior_beta: float = 0.5
    # prior std of its Coulomb deceleration F_c / M_BB [rad/s^2]: a geared joint's 1-10 mN m
    # on the PUMA wrist's 6.4e-4 kg m^2 is 1.6-16
    prior_coulomb: float = 10.0
    # a row slides (carries the Coulomb column) when both its ends move the same way faster
    # than this [rad/s], or than slide_velocity_std sensor std
    slide_velocity: float = 1e-3
    slide_velocity_std: float = 5.0
    # the Coulomb estimate is used only once this many posterior std above zero: a
    # frictionless joint's estimate is noise about 0, and predicting with it changes nothing
    # but the bits
    coulomb_significance: float = 4.0
    # ... and at least this large [rad/s^2]: the 2R reduction's misfit reads as friction on
    # a frictionless joint (PUMA, a2bar / M_BB = 2.59, masses 20 % and COMs 1 cm off: 0.08
    # "significant" after one cycle, 0 after two), while the lab arm's weakest, 1 mN m on a
    # 5.5e-3 kg m^2 link, is 0.18 ...
    coulomb_min: float = 0.15
    # ... or, on an arm whose coupling is weaker than the PUMA's, this fraction of its
    # a2bar / M_BB (the misfit is a part of the coupling it models; 0.15 at the PUMA's): a
    # UR5 wrist carrying a 2 kg tool (a2bar / M_BB = 0.67, M_BB ~0.36 kg m^2) turns 45 mN m
    # of friction into only 0.12 rad/s^2 (docs/tuning.md)
    coulomb_min_ratio: float = 0.058
    # ... unless the coasts confirm it: rows with the driver at rest (its reference still and
    # its acceleration under coast_accel [rad/s^2]) carry no coupling, so no misfit of the
    # 2R reduction; their own fit in (beta, c), the model's coupling taken out of the
    # driver's settling tail, with c coulomb_significance std above zero.  A Panda joint 6
    # with 6.6 mN m and a 0.77 kg tool slowed by 0.059 rad/s per second in each of five
    # coasts (0.35 -> 0.05 rad/s: Coulomb, not viscous), its sliding rows' c 0.057 at 80 std
    # but under the 0.058 a2bar / M_BB floor: the law coasted it to rest 0.4 rad short
    coast_accel: float = 1e-2
    # per-sample error of the free joint's mean acceleration the 2R row leaves out (the
    # held joints' small motions) [rad/s^2]; sensor noise adds sqrt(2) std_v / h
    row_std: float = 1e-2
    # a sample is a row of the 2R reduction only while the other actuated joints move slower
    # than this [rad/s]: a wrist failure (joint 6, 0.5 kg 5 cm off its axis) spinning at
    # 11 rad/s shakes the held wrist (99th percentile 0.25 rad/s), and rows from then drove
    # a3bar / M_BB from 1 to 0.39; with masses off by 20 % they move up to 1.2e-2 rad/s in a
    # cycle at full speed (1e-3 excluded nearly every row, and the model was never replaced)
    rigid_velocity: float = 0.05
    # the driver's reference must have moved this much [rad/s^2 * samples] before the
    # estimate replaces the model: a coast alone says nothing of the coupling
    min_excitation: float = 1.0


IDENTIFICATION = IdentificationTuning()


class CouplingIdentifier:
    """``add(qd_nz, qd_nz_ref, q_B, qd_B)`` once per control sample of phase 2;
    ``coupling()`` is the least-squares coupling (the model's until the driver has been
    driven), ``beta`` the free joint's viscous decay.

    The driver's velocity should be the filtered estimate (it moves after its reference
    has stopped -- a settling tail under model error whose coupling a reference would
    leave to the decay term), and excitation is counted on its reference: a quantized
    encoder's raw differenced velocity puts ~0.3 rad/s^2 of noise on each sample's
    acceleration, which as a regressor biased the estimate toward zero (0.89 for 2.38)
    and counted as excitation during coasts."""

    def __init__(self, model: Coupling, period: float, velocity_std: float = 0.0,
                 tuning: IdentificationTuning = IDENTIFICATION, differenced: bool = False
                 ) -> None:
        self.model, self.h, self.tuning = model, period, tuning
        # the velocity readings are differenced positions (a quantized encoder, no
        # tachometer): each the mean over the period before it.  The driver's is then
        # taken as read too, not filtered, so that both lag alike (docs/tuning.md), and the
        # rows are blocks (below): a differenced reading's error does not grow with the
        # velocity change a block spans, so the accelerations' error shrinks with it
        self.differenced = differenced
        m = model.m_bb
        prior = np.array([model.a3bar / m, model.a2bar * math.cos(model.qB_offset) / m,
                          -model.a2bar * math.sin(model.qB_offset) / m, 0.0, 0.0])
        std = np.array([tuning.prior_a3 * abs(prior[0]) or tuning.prior_a3,
                        tuning.prior_coupling * model.ratio,
                        tuning.prior_coupling * model.ratio, tuning.prior_beta,
                        tuning.prior_coulomb])
        std = np.maximum(std, 1e-12)
        # two fits: every row in (t0, t1, t2, beta), and the rows where the link slides in
        # (t0, t1, t2, beta, c) -- a link at rest is held by whatever friction it takes
        self._info = np.diag(1.0 / std**2)
        self._rhs = self._info @ prior
        self._info4 = self._info[:4, :4].copy()
        self._rhs4 = self._rhs[:4].copy()
        # the coasts' own fit in (beta, c), the model's coupling taken out (theta)
        self._coupling_prior = prior[:3]
        self._info_coast = np.diag(1.0 / std[3:] ** 2)
        self._rhs_coast = np.zeros(2)
        # differenced readings: rows of `block` samples each, their mean acceleration the
        # velocity change over the block, long enough that its reading error stays under
        # row_std (14 samples for 2^18 steps a turn at 10 ms)
        self.block = 1 if not differenced else max(1, math.ceil(
            math.sqrt(2.0) * velocity_std / (period * tuning.row_std) - 1e-9))
        n_h = self.block * period
        self._weight = 1.0 / (tuning.row_std**2 + 2.0 * velocity_std**2 / n_h**2)
        self._slide = max(tuning.slide_velocity, tuning.slide_velocity_std * velocity_std)
        self._last: tuple[float, float, float, float] | None = None
        self._rows: list[tuple[np.ndarray, float, float | None]] = []   # the open block
        self.excitation = 0.0     # sum of |qdd_1 reference| over the samples seen [rad/s^2]

    def add(self, v1: float, v1_ref: float, qB: float, wB: float, rigid: bool = True) -> None:
        """One sample.  ``rigid``: the other actuated joints are still (the 2R reduction
        holds); a row ending on a sample where they are not is left out."""
        last = self._last
        self._last = (v1, v1_ref, qB, wB)
        if last is None or not rigid:
            self._rows = []              # a block is of consecutive rows only
            return
        h = self.h
        v1a, v1_refa, qBa, wBa = last
        a = (v1 - v1a) / h                       # the driver's acceleration over the sample
        v2 = (v1a * v1a + v1a * v1 + v1 * v1) / 3.0   # mean of qd_1^2 (qd_1 linear in t)
        qm = 0.5 * (qBa + qB)
        s = self.model.sign
        c, sn = math.cos(qm), math.sin(qm)
        phi = np.array([-a, -(c * a + s * sn * v2), -(sn * a - s * c * v2),
                        -0.5 * (wBa + wB)])
        y = (wB - wBa) / h
        self.excitation += abs(v1_ref - v1_refa) / h
        sliding = min(wBa * math.copysign(1.0, wB), abs(wB)) > self._slide
        if sliding:
            coulomb = -math.copysign(1.0, wB)     # the Coulomb column, friction known
        elif abs(wBa) + abs(wB) > 2 * self._slide:
            coulomb = 0.0                         # moving, not one way: in that fit, no c
        else:
            coulomb = None                        # at rest: left out of that fit
        if sliding and v1_ref == 0.0 and v1_refa == 0.0 and abs(a) < self.tuning.coast_accel:
            self._add_coast_row(phi, y, coulomb)
        if self.block == 1:
            self._add_row(phi, y, coulomb)
            return
        self._rows.append((phi, y, coulomb))
        if len(self._rows) == self.block:
            rows, self._rows = self._rows, []
            n = len(rows)
            cs = [r[2] for r in rows]
            self._add_row(sum(r[0] for r in rows) / n, sum(r[1] for r in rows) / n,
                          None if None in cs else sum(cs) / n)

    def _add_row(self, phi: np.ndarray, y: float, coulomb: float | None) -> None:
        """One row into both fits (the Coulomb one only with its column, where the link
        slid or moved throughout)."""
        w = self._weight
        self._info4 += w * np.outer(phi, phi)
        self._rhs4 += w * y * phi
        if coulomb is not None:
            phi5 = np.append(phi, coulomb)
            self._info += w * np.outer(phi5, phi5)
            self._rhs += w * y * phi5

    def _add_coast_row(self, phi: np.ndarray, y: float, coulomb: float) -> None:
        """A sliding row with the driver at rest, into the coasts' (beta, c) fit."""
        w = self._weight
        row = np.array([phi[3], coulomb])
        self._info_coast += w * np.outer(row, row)
        self._rhs_coast += w * (y - float(phi[:3] @ self._coupling_prior)) * row

    def _coasts_confirm(self) -> bool:
        c, std = self.coast_friction()
        return c > self.tuning.coulomb_significance * std

    def coast_friction(self) -> tuple[float, float]:
        """(c, its posterior std) of the coasts' own fit (coast_accel)."""
        est = np.linalg.solve(self._info_coast, self._rhs_coast)
        return float(est[1]), math.sqrt(float(np.linalg.inv(self._info_coast)[1, 1]))

    @property
    def identified(self) -> bool:
        return self.excitation >= self.tuning.min_excitation

    def theta(self) -> np.ndarray:
        """(t0, t1, t2, beta, c), the posterior mean: the sliding rows' fit when its c is
        coulomb_significance posterior std above 0, else every row's fit with c = 0 (a
        frictionless joint's c is noise that would take part of beta's column, the two
        being alike while the link turns one way)."""
        full = np.linalg.solve(self._info, self._rhs)
        cov = np.linalg.inv(self._info)
        std_c, std_beta = math.sqrt(float(cov[4, 4])), math.sqrt(float(cov[3, 3]))
        # and only with a viscous decay that stays physical: with a quantized encoder's
        # differenced velocity the two columns traded off, beta -0.75 /s against c 0.18
        tn = self.tuning
        floor = min(tn.coulomb_min, tn.coulomb_min_ratio * self.model.ratio)
        if full[4] > tn.coulomb_significance * std_c and \
                full[3] > -tn.coulomb_significance * std_beta and \
                (full[4] > floor or self._coasts_confirm()):
            return full
        return np.append(np.linalg.solve(self._info4, self._rhs4), 0.0)

    def coupling(self) -> Coupling:
        """The identified coupling (the model's until :attr:`identified`)."""
        if not self.identified:
            return self.model
        t0, t1, t2, _, _ = self.theta()
        m = self.model.m_bb
        return dataclasses.replace(self.model, a3bar=float(t0 * m),
                                   a2bar=float(math.hypot(t1, t2) * m),
                                   qB_offset=float(math.atan2(-t2, t1)))

    @property
    def beta(self) -> float:
        """The free joint's viscous decay [1/s] (never negative: a coast does not speed up)."""
        return max(float(self.theta()[3]), 0.0) if self.identified else 0.0

    @property
    def coulomb(self) -> float:
        """The free joint's Coulomb deceleration F_c / M_BB [rad/s^2] (0 until identified, and
        while not significant: :meth:`theta`)."""
        return float(self.theta()[4]) if self.identified else 0.0
