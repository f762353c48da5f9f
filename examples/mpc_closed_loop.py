"""NMPC tracking a figure eight on a plant that is 20 % heavier than the model, with wheel
friction, sensor noise and a one-sample input delay; RTI against the converged backend.

Run: .venv/bin/python examples/mpc_closed_loop.py [OUT_DIR]

Writes mpc_rti.png and mpc_fatrop.png into OUT_DIR (default out/examples/mpc). Set
``OMNICTRL_EXAMPLE_SHORT=1`` for a quick run (2 s of the 20 s figure eight).
"""

import os
import sys
from pathlib import Path

import numpy as np

import omnictrl as oc
from omnictrl.fileio import savefig
from omnictrl.plotting import plot_closed_loop

SHORT = os.environ.get("OMNICTRL_EXAMPLE_SHORT", "") not in ("", "0")


def main(argv: list[str]) -> int:
    out = Path(argv[0] if argv else "out/examples/mpc")
    out.mkdir(parents=True, exist_ok=True)
    model = oc.OmniRobot(oc.RobotParams())
    plant = oc.OmniRobot(model.params.scaled(mass=1.2, Iz=1.2, friction=2e-3))
    ref = oc.Lemniscate(amplitude=1.0, period=20.0)
    disturbances = oc.Disturbances(noise_std=(1e-3, 1e-3, 2e-3, 5e-3, 5e-3, 1e-2), seed=0, input_delay=True)
    x0 = ref.state(0.0) + np.array([0.05, -0.05, 0.1, 0, 0, 0])
    T = 2.0 if SHORT else 20.0
    for backend in ("rti", "fatrop"):
        ctrl = oc.NMPC(model, horizon=20, dt=0.05, backend=backend)
        res = oc.closed_loop(plant, ctrl, ref, T, x0=x0, disturbances=disturbances, name=f"NMPC {backend}")
        s = res.summary()
        print(
            f"{backend:7s} RMSE {s['position RMSE [m]'] * 1e3:6.2f} mm, max {s['position max error [m]'] * 1e3:6.2f} mm, "
            f"step median {s['solve time median [ms]']:.3f} ms (p95 {s['solve time p95 [ms]']:.3f}), fallbacks {s['fallbacks']}"
        )
        fig, _ = plot_closed_loop(res, model.params, title=f"NMPC {backend}")
        savefig(fig, out / f"mpc_{backend}.png", dpi=100)
    print(f"figures mpc_rti.png, mpc_fatrop.png in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
