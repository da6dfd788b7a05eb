"""The library from top to bottom, no helpers: load, perturb, build controllers, simulate, plot.

    python examples/tour.py            # writes tour.png next to where it runs

The paper's two-link arm (Sect. 4): the nominal model the controllers know, an "actual" arm with
twice the masses and 1.2x the link lengths, the paper's reference, disturbance and initial state.
"""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import hybridctl as hc  # noqa: E402

# 1. The nominal model (what the controllers know) and the actual arm (what they drive).
nominal = hc.load_model("two_link")                              # bundled URDF, g = 9.8 m/s²
actual = hc.perturb(nominal, mass_scale=2.0, length_scale=1.2)   # writes the perturbed URDF to a cache
reference = hc.trajectories.paper_two_link()                     # q_d(t), v_d(t), a_d(t)
disturbance = hc.disturbances.paper_two_link()                   # τ_d = [5 e^-t, -5 e^-t] N·m

# 2. Two controllers: computed torque (8), and the hybrid law (11) with P from inequality (17).
ctc = hc.ComputedTorque(nominal, Kp=100.0, Kv=50.0)
hybrid = hc.HybridController(nominal)                            # the designed configuration
print("P satisfies (17) with residual", hybrid.residual, "and rho =", hybrid.rho)

# 3. The same plant, reference and disturbance for both: a PinocchioPlant (RK4, 1 ms ZOH).
runs = {}
for name, controller in (("ctc", ctc), ("hybrid", hybrid)):
    plant = hc.PinocchioPlant(actual)
    runs[name] = hc.simulate(plant, controller, reference, T=10.0, q0=[2.0, 2.0], disturbance=disturbance)
    print(f"{name:>6}: L2 = {runs[name].l2()} rad, chattering = {hc.metrics.chattering(runs[name].tau, 1e-3)} N·m/s")

# 4. Plot the tracking error of joint 2 for both.
fig, ax = plt.subplots(figsize=(6, 3))
for name, r in runs.items():
    ax.plot(r.t, r.e[:, 1], label=name)
ax.set_xlabel("t [s]")
ax.set_ylabel("e2 [rad]")
ax.legend()
fig.tight_layout()
fig.savefig("tour.png", dpi=100)
print("wrote tour.png")
