"""Static equilibrium of the elastic foot: the batched Newton solve over many stance instants against a per-instant
loop of the same solver and against Exudyn's damped settling (the second implementation), plus eq. 25."""

from __future__ import annotations

import numpy as np
from _timing import seconds

from mobilebody.model.foot import ElasticFoot, ExudynFoot, identify, static_equilibrium

INSTANTS = 2000


def _loads(m):
    s = np.linspace(0.05, 0.95, m)
    vertical = 700.0 * (0.7 + 0.4 * np.sin(np.pi * s))
    cop = -0.03 + 0.18 * s
    force = np.column_stack([np.zeros(m), -vertical])
    return np.zeros(m), force, cop * vertical, np.column_stack([np.full(m, 0.08), np.zeros(m), np.zeros(m)])


def main():
    foot = ElasticFoot()
    ankle_x, force, moment, guess = _loads(INSTANTS)
    batched = seconds(lambda: static_equilibrium(foot, ankle_x, force, moment, guess), repeat=3)
    n_loop = 100
    loop = seconds(lambda: [static_equilibrium(foot, ankle_x[i:i + 1], force[i:i + 1], moment[i:i + 1],
                                               guess[i:i + 1]) for i in range(n_loop)])
    linear = ElasticFoot(contact_exponent=1.0, contact_stiffness=3e5, hind_com=(0.0, 0.0), fore_com=(0.0, 0.0))
    n_exudyn = 3
    exudyn = seconds(lambda: ExudynFoot(linear, friction=0.0).settle(force[:n_exudyn], moment[:n_exudyn], 2.0))
    print(f"foot static equilibrium, {INSTANTS} instants: batched {batched * 1000:.1f} ms "
          f"({INSTANTS / batched:,.0f} instants/s); per-instant loop {n_loop / loop:,.0f} instants/s "
          f"({(INSTANTS / batched) / (n_loop / loop):.0f}x slower); Exudyn damped settling "
          f"{n_exudyn / exudyn:,.1f} instants/s")
    m = 14
    ankle_x, force, moment, guess = _loads(m)
    truth = static_equilibrium(foot, ankle_x, force, moment, guess)
    start = foot.with_design(foot.design() * np.array([1.15, 0.9, 1.1, 0.9, 1.1]))
    elapsed = seconds(lambda: identify(start, ankle_x, force, moment, truth[:, 0], truth[:, 1]))
    print(f"eq. 25 identification, {m} instants, 5 parameters from 10-15 % off: {elapsed:.2f} s")


if __name__ == "__main__":
    main()
