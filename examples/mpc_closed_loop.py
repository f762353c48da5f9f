"""NMPC tracking a figure eight on a plant that is 20 % heavier than the model, with wheel
friction, sensor noise and a one-sample input delay; RTI against the converged backend.

Run: .venv/bin/python examples/mpc_closed_loop.py [OUT_DIR]
"""

import sys
from pathlib import Path

import numpy as np

import omnictrl as oc
from omnictrl.plotting import plot_closed_loop

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples/mpc")
out.mkdir(parents=True, exist_ok=True)
model = oc.OmniRobot(oc.RobotParams())
plant = oc.OmniRobot(model.params.scaled(mass=1.2, Iz=1.2, friction=2e-3))
ref = oc.Lemniscate(amplitude=1.0, period=20.0)
disturbances = oc.Disturbances(noise_std=(1e-3, 1e-3, 2e-3, 5e-3, 5e-3, 1e-2), seed=0, input_delay=True)

for backend in ("rti", "fatrop"):
    ctrl = oc.NMPC(model, horizon=20, dt=0.05, backend=backend)
    res = oc.closed_loop(plant, ctrl, ref, 20.0, x0=ref.state(0.0) + np.array([0.05, -0.05, 0.1, 0, 0, 0]), disturbances=disturbances)
    s = res.summary()
    print(
        f"{backend:7s} RMSE {s['position RMSE [m]'] * 1e3:6.2f} mm, max {s['position max error [m]'] * 1e3:6.2f} mm, "
        f"step median {s['solve time median [ms]']:.3f} ms (p95 {s['solve time p95 [ms]']:.3f}), fallbacks {s['fallbacks']}"
    )
    fig, _ = plot_closed_loop(res, model.params, title=f"NMPC {backend}")
    fig.savefig(out / f"mpc_{backend}.png", dpi=100)
print(f"figures in {out}")
