"""pytorch-mppi adapter: MPPI on a joint-velocity system driven to the manifold by the field costs.

pytorch-mppi is in the dev extra, so these tests run (never skip) in a development install.
"""
import torch

from torch_manifold.integrations import ManifoldMPPICost, joint_velocity_dynamics, make_mppi

from projection_fields import planar


def test_costs_shapes_and_values():
    task, target, gp, samples = planar()
    cost = ManifoldMPPICost(gp, running_weight=2.0, terminal_weight=3.0, control_weight=0.5)
    x = samples.q[:4] + 0.3
    u = torch.ones(4, 3, dtype=torch.float64)
    d = gp.distance(x)
    torch.testing.assert_close(cost.running(x, u), 2.0 * 0.5 * d**2 + 0.5 * 0.5 * 3.0)
    states = x.reshape(1, 4, 1, 3).expand(1, 4, 5, 3)
    torch.testing.assert_close(cost.terminal(states, None), 3.0 * 0.5 * d.reshape(1, 4) ** 2)
    dyn = joint_velocity_dynamics(0.1)
    torch.testing.assert_close(dyn(x, u), x + 0.1)


def test_mppi_drives_the_arm_to_the_manifold():
    torch.manual_seed(0)
    task, target, gp, samples = planar()
    q = samples.q[0] + torch.tensor([0.5, -0.4, 0.3], dtype=torch.float64)
    d0 = float(gp.distance(q))
    r0 = float(task.residual(q, target).norm())
    assert d0 > 0.2
    dt = 0.05
    ctrl = make_mppi(gp, dt=dt, num_samples=128, horizon=8, noise_sigma=0.5)
    for _ in range(40):
        u = ctrl.command(q)
        q = q + dt * u
    assert float(gp.distance(q)) < 0.1 * d0
    assert float(task.residual(q, target).norm()) < 0.2 * r0
