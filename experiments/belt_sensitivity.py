"""How the shoulder belt's compliance shapes the crash (evidence for a SPEC question).

SPEC section 4 gives the shoulder belt 100 % elongation at 11120 N (k = 11120 / L0, about
23 kN/m).  Stopping a torso of about 35 kg from the 17 m/s pulse with that stiffness takes
sqrt(35 * 17^2 / 23e3) = 0.66 m of stretch, more than the chest-to-knee distance; the simulated
torso pitches far forward over the lap belt and the foot forces peak on the rebound, long after
the publication's 60 ms.  This script prints, for a few belt strains and random stimulation sets,
the torso's forward pitch, the hip's rise and when the peaks occur.

Run: ``python experiments/belt_sensitivity.py [--sets 20]``
"""

from __future__ import annotations

import argparse
import math

import numpy as np

import brake_env


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", type=int, default=20)
    parser.add_argument("--strains", type=float, nargs="+", default=[1.0, 0.4, 0.15])
    args = parser.parse_args()
    stimulations = np.random.default_rng(0).uniform(0, 1, (args.sets, 6))
    print("strain  min HAT angle  hip rise  median t_F_RF  median t_F_AJ  mean F_CF  mean F_AJ")
    for strain in args.strains:
        params = brake_env.ModelParams().replace(
            belts={"shoulder_strain_at_reference": strain})
        pitch, rise, t_rf, t_aj, f_cf, f_aj = [], [], [], [], [], []
        for u in stimulations:
            result = brake_env.simulate_trial(u, params=params, record=True)
            if result.unstable:
                continue
            rec = result.record
            crash = slice(rec.impact_index, None)
            pitch.append(math.degrees(rec.state[crash, 2].min()))
            rise.append(rec.state[crash, 1].max() - rec.state[rec.impact_index, 1])
            t_rf.append(result.peaks["t_F_RF"] * 1e3)
            t_aj.append(result.peaks["t_F_AJ"] * 1e3)
            f_cf.append(result.peaks["F_CF"])
            f_aj.append(result.peaks["F_AJ"])
        print(f"{strain:6.2f}  {np.mean(pitch):10.0f} deg  {np.mean(rise):6.2f} m"
              f"  {np.median(t_rf):9.0f} ms  {np.median(t_aj):10.0f} ms"
              f"  {np.mean(f_cf):7.0f} N  {np.mean(f_aj):7.0f} N")


if __name__ == "__main__":
    main()
