"""The table engine: every mission of `uvms table` as a lane of ONE compiled program (`Job`).

The controllers are members of a `controllers.switch`, the scenarios one `scenarios.stack`
(kind "mixed"); the β-choice lanes run perturbed draws (`perturbed`) of S1 and S2.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .mission import CONTROLLERS


BETA_SCENARIOS = ("S1", "S2")          # β is chosen on these (the paper's set-point and tracking)
BETA_SEEDS = (1, 2)                    # ... on these perturbed draws (the table reports none)
# σ of the β-choice perturbations: initial position [m] and Euler angles [rad], log-scale of
# the current amplitudes, current phases [rad]
BETA_SPREAD = dict(p0=0.1, att0=0.02, cur_scale=0.2, cur_phase=0.5)


def perturbed(scn, seed):
    """The scenario with its initial pose and current perturbed by draw `seed` of BETA_SPREAD
    (host-side NumPy; the same numbers in every process)."""
    import jax.numpy as jnp
    rng = np.random.default_rng(seed)
    n = lambda: jnp.asarray(rng.normal(size=3), scn.p0.dtype)
    sp = BETA_SPREAD
    return dataclasses.replace(scn, p0=scn.p0 + sp["p0"] * n(), att0=scn.att0 + sp["att0"] * n(),
                               cur_amp=scn.cur_amp * jnp.exp(sp["cur_scale"] * n()),
                               cur_phase=scn.cur_phase + sp["cur_phase"] * n())


_PROGRAM: dict = {}


@dataclasses.dataclass
class Job:
    """Every mission of the table as lanes of ONE compiled program.

    A lane is (scenario, controller, β) for a reported (deterministic) mission: the three
    baselines once per scenario, the proposed controller once per β of the grid on every
    scenario shown; and (scenario, "proposed", β, seed) for the choice of β: S1 and S2 on
    `BETA_SEEDS` disturbance draws. The controllers are members of one `controllers.switch` (the lane's
    index picks one), the scenarios one `scenarios.stack` (kind "mixed": S3's lanes run
    the IK planner and score the tip), and the lanes are vmapped and sharded over the
    devices. The program depends on the model's structure, dtype, dt, duration, substeps,
    delay, the sensors' presence and delays and the number of lanes only: every gain value,
    scenario number and sensor σ is an argument (the sensors spec is shared by the lanes;
    with no Disturbance its noise follows `Sensors.key`)."""
    lanes: list            # [(scenario, controller, beta or None)]
    missions: dict         # (scenario, controller) -> Mission (host-side data of the lane)
    steps: int

    @staticmethod
    def plan(scen, ctrls, betas) -> tuple:
        """(lanes, scenarios whose missions the lanes need) of these scenarios, controllers and
        β values (see the class notes)."""
        lanes = []
        for s in scen:
            for c in ctrls:
                lanes += [(s, c, b) for b in betas] if c == "proposed" else [(s, c, None)]
        shown = list(scen)
        if "proposed" in ctrls and len(betas) > 1:
            lanes += [(s, "proposed", b, k) for s in BETA_SCENARIOS for b in betas for k in BETA_SEEDS]
            shown += [s for s in BETA_SCENARIOS if s not in shown]
        return lanes, shown

    @staticmethod
    def make(lanes, missions) -> "Job":
        """The job of `plan`'s lanes, with missions {(scenario, controller): Mission} for every
        scenario `plan` names and every controller of CONTROLLERS (`config.job.table_job`)."""
        return Job(lanes=lanes, missions=missions, steps=next(iter(missions.values())).scenario.steps)

    def _lane_data(self):
        """Per lane: the switch controller's gains (Combined) and the scenario (perturbed on
        the β-choice lanes), stacked."""
        import jax
        import jax.numpy as jnp
        from uvms_jax import scenarios
        from .mission import switch_gains
        rows = []
        for s, c, beta, *seed in self.lanes:
            by_ctrl = {name: self.missions[(s, name)] for name in CONTROLLERS}
            g = by_ctrl[c].gains.vehicle
            if c == "proposed" and beta is not None:
                g = dataclasses.replace(g, beta=jnp.asarray(beta, g.beta.dtype))
            scn = by_ctrl[c].scenario
            rows.append((switch_gains(by_ctrl, c, g), perturbed(scn, seed[0]) if seed else scn))
        rows += [rows[-1]] * (-len(rows) % jax.device_count())   # pad to a multiple of the devices
        gains = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[r[0] for r in rows])
        return gains, scenarios.stack([r[1] for r in rows])

    def program(self):
        """The jitted table program (one per sensor structure in the process)."""
        from .mission import sensor_structure
        m = next(iter(self.missions.values()))
        key = ("fn",) + sensor_structure(m.sensors, m.scenario.dt)
        if key in _PROGRAM:
            return _PROGRAM[key]
        import jax
        from uvms_jax import ik
        from uvms_jax.rollout import simulate
        from .compile_options import fast
        from .mission import switch_controller
        controller, planner = switch_controller(), ik.make()

        def fn(gains, scn, model, nominal, q0, planner_params, sensors):
            def one(g, sc):
                J, carry, _ = simulate(model, controller, g, nominal, sc, None, q0=q0, planner=planner,
                                       planner_params=planner_params, sensors=sensors)
                return J, carry.diverged, carry.health
            return jax.vmap(one)(gains, scn)
        _PROGRAM[key] = jax.jit(fn, compiler_options=fast())    # compile-bound: compile_options
        return _PROGRAM[key]

    def arguments(self):
        """The program's arguments, lanes sharded over the devices."""
        from uvms_jax import ik
        from .devices import shard_leading
        from .devices import batch_mesh, replicate
        gains, scn = self._lane_data()
        mesh = batch_mesh(scn.tip_task.shape[0])
        m = next(iter(self.missions.values()))               # model, nominal, q0: the same in every lane
        params = ik.IKParams.default(m.q0, m.q0.dtype)
        return (shard_leading(gains, mesh), shard_leading(scn, mesh),
                *replicate((m.model, m.nominal, m.q0, params, m.sensors), mesh))

    @property
    def n_lanes(self) -> int:
        return len(self.lanes)

    def run(self, compiled=None, arguments=None):
        """{lane: (J (8,) float, diverged bool, health (n_act + 2,))} of every lane (`compiled`: the
        program's executable for `arguments`, as `program().lower(*arguments).compile()` gives it)."""
        arguments = self.arguments() if arguments is None else arguments
        J, div, h = (compiled or self.program())(*arguments)
        J, div, h = np.asarray(J, float), np.asarray(div, bool), np.asarray(h, float)
        return {lane: (J[i], bool(div[i]), h[i]) for i, lane in enumerate(self.lanes)}
