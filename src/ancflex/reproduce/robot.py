"""The seed's third example (section 3(2), Figs. 5-6): a flexible strip that moves by flipping.

A phosphor-bronze strip (seed: thickness 0.6 mm, height 0.35 m) stands on the floor with its
lower end clamped on a ball-screw carriage.  The carriage moves horizontally so as to pump
energy into the strip's first bending mode (phases 1-2, "self-excited" drive); when the tip
pin reaches the floor it is caught by a latch (phase 3: a state event located in time, the
pin holds the position and leaves the rotation free, the catch is inelastic); a short delay
later the lower latch opens (phase 4) and the strip, now standing on its former tip, is
excited again from there.  Repeated, the strip moves end over end like a floor gymnast.

The robot is a scenario, ``examples/flipping_robot.toml`` (:meth:`FlippingRobot.from_scenario`;
every value the seed leaves open is a documented field of :class:`FlippingRobot`, the
choices and the reasons are in ``docs/robot.md``), and it is assembled from library parts:

* :class:`~ancflex.constraints.drives.ClampDrive` units at both ends (a pin catch and a clamp
  on a :class:`~ancflex.constraints.drives.LimitedDrive` ball-screw carriage with stroke,
  velocity and acceleration limits);
* :class:`~ancflex.floor_contact.FloorContact` (penalty floor with Coulomb friction);
* a zero-order-hold :class:`~ancflex.control.sampled.SampledLoop` at ``sample_rate`` that
  drives the standing foot's carriage with the designed output feedback
  (:func:`design_controller`) or the heuristic saturated velocity feedback, through the drive
  limiter (the limits hold exactly);
* the latch rules of :mod:`ancflex.constraints.latch_rules` (catch on the floor, delayed
  release, ratchet), located state events.

The mechanism on the new foot is our assumption (the seed only says the inverted strip "is
excited again"): **every latch is a clamp-and-drive unit like the first one**.  The tip pin is
caught as a pin (position fixed, rotation free); when the old foot is released (phase 4) the
new latch also locks the rotation (at the angle the tip has then; an inelastic lock of the
rotation, energy loss recorded), and by default (``new_foot_lock = "wrist"``, not seed
hardware) a wrist in the latch turns the clamped end upright (a prescribed rest-to-rest turn,
``wrist_time``) before its own carriage takes over the self-excitation with the law designed
again on the upright strip.  The free end then lands ahead of the new foot again: the robot
keeps flipping.  With the seed's hardware only (``"landing"``, ``"vertical"``, also with
``latched_push``) it flips once; ``docs/robot.md`` has the search and the numbers.
"""
from __future__ import annotations

import json
import math
import textwrap
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .. import Material, Model
from ..constraints.drives import ClampDrive, DriveLimits, LimitedDrive, limited_acceleration
from ..constraints.latch_rules import DelayedRelease, FloorCatch, UprightLock
from ..control.sampled import (
    OutputFeedback,
    SampledLoop,
    SampleEventFilter,
    SaturatedVelocityFeedback,
    relative_outputs,
)
from ..drag import QuadraticDrag
from ..elements.cable import Section
from ..errors import ConvergenceError
from ..floor_contact import FloorContact
from ..integrate import simulate
from ..io import plots
from ..mesh.lines import straight_line

#: the built-in scenario (a copy of ``examples/flipping_robot.toml``)
BUILTIN = Path(__file__).resolve().parents[1] / "scenarios" / "builtin" / "flipping_robot.toml"

#: the drive of the first version of this module (kept for callers): a limited carriage
Carriage = LimitedDrive
__all__ = [
    "Carriage",
    "ClampDrive",
    "FlippingRobot",
    "FloorContact",
    "LimitedDrive",
    "RobotController",
    "build",
    "energy_balance",
    "limited_acceleration",
    "run",
    "simulate_robot",
]


@dataclass
class FlippingRobot:
    """Parameters of the flipping-robot example (seed values where it gives them; ours are
    marked *assumed*; the reasons are in ``docs/robot.md``).

    Attributes
    ----------
    length : float
        Strip length (seed: height 0.35 m).
    thickness : float
        Strip thickness (seed: 0.6 mm); the in-plane (bending) dimension.
    width : float
        Strip width (*assumed* 20 mm); out of plane, enters the area, the bending stiffness
        and the drag.
    E : float
        Young's modulus (*assumed* 110 GPa, typical of phosphor bronze, e.g. C5191/C5210).
    rho : float
        Density (*assumed* 8800 kg/m^3, typical of phosphor bronze).
    elements : int
        Planar ANCF cable elements (*assumed* 12).
    damping_ratio : float
        Structural damping ratio of the first bending mode of the clamped strip (*assumed*
        0.005, a lightly damped metal strip); realised as Rayleigh ``beta`` on the constant
        bending stiffness: ``beta = 2 zeta / omega_1`` (then mode 2 has ``zeta * omega_2 /
        omega_1``).
    drag_cd : float
        Drag coefficient of the strip on its width (*assumed* 2.0, a flat plate normal to the
        flow).
    rho_air : float
        Air density [kg/m^3].
    g : float
        Gravity [m/s^2] along -Y.
    stroke : float
        Half stroke of each carriage about its home position (*assumed* 0.1 m).
    v_max, a_max : float
        Carriage velocity and acceleration limits (*assumed* 1 m/s, 20 m/s^2).
    gain : float
        Velocity-feedback gain [1/s] (*assumed* 2.5, calibrated so that the first landing
        falls in the seed's fifth panel, 4-5 s; higher gains land sooner, e.g. 6: 1.6 s).
    kp, kd : float
        Weak centring of the carriage (*assumed* 4 1/s^2, 2 1/s: ~0.3 Hz, far below the
        strip's 2.7 Hz).
    sample_rate : float
        Controller sample rate (*assumed* 500 Hz, like the seed's DSP loop).
    perturbation : float
        Initial horizontal tip velocity [m/s] that starts the self-excitation (the strip
        starts straight and at rest otherwise).
    latch_delay : float
        Time from the tip landing to the release of the old foot (phase 3 -> 4, *assumed*
        0.2 s; the seed: "shortly after").
    floor : float
        Floor height [m] (the clamped foot stands on it).
    contact_k, contact_b : float
        Floor penalty stiffness per node [N/m] and Hunt-Crossley damping [s/m] (*assumed* 2e3
        and 5: a node carrying the whole strip's weight sinks 0.2 mm; an approach at 0.2 m/s
        doubles the force).  The floor only matters for the strip's free end after a release
        and for parts of the strip that touch down; the landing tip is caught by its latch.
    arm_height : float
        The landing latch is armed once the end that will land has been higher than this
        above the floor (so a just-released foot is not caught again where it stands).
    friction, friction_v_eps : float
        Coulomb friction coefficient of the strip on the floor (*assumed* 0.5) and the
        regularisation velocity of its ``tanh`` law [m/s].
    landing_side : int
        +1: only a landing ahead of the foot (+X) is caught (the robot moves towards +X);
        -1 behind; 0 either side.  *Assumed* +1: with the designed law the inverted strip
        swings its free end back over the old footprint; a latch that caught it there would
        fold the strip flat on the floor (and the lock at ~88 degrees makes the integrator
        spike), so only forward landings are caught.
    new_foot_lock : {"wrist", "landing", "vertical"}
        How the new foot's rotation is locked after the old foot is released.  "wrist"
        (*assumed* default): the latch clamps the rotation at once (at the angle the tip has
        at the release, an inelastic lock) and then a wrist in the latch turns the clamped
        tangent, rest to rest, to ``wrist_lean_deg`` from the upright in ``wrist_time``
        (quintic profile, C2; the carriage holds meanwhile); then the law is designed again
        there and the carriage excites the strip.  "landing": lock at the landing angle and
        excite from there (the strip leans back ~60 degrees over its old footprint and, with
        our parameters, never lands ahead again).  "vertical": the pin stays free to rotate
        while the released strip springs up, and a ratchet locks the rotation when the strip
        passes through the upright at that end (a located state event); with our parameters
        the strip never gets upright on its pin, so it stops after one flip.
    wrist_time : float
        Duration of the wrist turn [s] (*assumed* 0.3 s: about 60 degrees at a peak rate of
        6.2 rad/s; the measured peak torque is in ``summary.json``, ``wrist``).
    wrist_lean_deg : float
        Lean of the new foot after the wrist turn [deg from the upright, + towards +X]
        (*assumed* 0: the strip stands upright, as at the start).
    max_flips : int
        Stop exciting after this many flips (the carriage then holds).
    t_end : float
        Simulated time (*assumed* 9.25 s: three flips; the seed's Fig. 6 shows six 1 s
        panels, 6 s, and one flip).
    h : float
        Time step (*assumed* 1e-3 s = half the sample period).
    rho_inf : float
        Generalized-alpha spectral radius (*assumed* 0.9).
    frame_dt : float
        Interval of the drawn shapes in the panels (seed: 0.05 s).
    panel : float
        Time span of one panel (seed: 1 s).
    gif_fps : int
        Animation frames per second (one frame per ``1 / gif_fps`` s of simulated time).
    controller : {"designed", "heuristic"}
        "designed" (default): output feedback ``a = -K y`` on ``y = [w, x - x_home, w_dot,
        x_dot]`` with the gains placed on the reduced model's linearised, sampled (ZOH) state
        equation (:func:`design_controller`); "heuristic": the saturated velocity feedback
        ``gain``/``kp``/``kd`` above.  Both go through the same drive limiter.
    growth_rate : float
        Designed growth rate [1/s] of the first bending mode (the real part of its placed
        closed-loop pair; the imaginary part is kept at the open loop's damped frequency).
        *Assumed* 1.5 1/s: the tip amplitude doubles every 0.46 s.
    carriage_poles : tuple of float
        The placed carriage pair ``-sigma_c +- i omega_c`` [1/s] (*assumed* (1.5, 1.5):
        0.34 Hz, damping ratio 0.71, far below the strip's 2.6 Hz).
    design_modes : int
        Craig-Bampton fixed-interface modes of the design model (boundary: the two end nodes).
    redesign_on_lock : bool
        At every new foot, linearise about that foot's own static equilibrium (clamped at its
        lock angle) and place the same poles there (otherwise keep the upright gains).
    nu : float
        Poisson's ratio of the material (not used by the planar cable; kept for the scenario's
        material table).
    compare_reduced : bool
        Also run the Craig-Bampton robot (``design_modes``) in the same closed loop and
        compare flips, landing times and positions (``summary.json``, ``reduced_comparison``;
        ``robot_reduced.png``).
    redesign_growth_rate : float or None
        Growth rate [1/s] placed at every later foot (the redesigns); ``None`` (default):
        ``growth_rate``.
    reduced_modes : int or None
        Fixed-interface modes of the reduced model simulated by ``compare_reduced`` (default
        ``None``: the design model's ``design_modes``).
    latched_push : float
        While the caught end is latched (phase 3), the old foot's carriage moves this far
        [m] towards the caught end (a PD track of the target, ``push_frequency``, through the
        drive limiter) before the release: the arch is compressed, the caught end stands
        steeper and the release recoils harder.  0 (default): the carriage brakes and holds.
        Part of the seed-hardware search (``docs/robot.md``).
    push_frequency : float
        Natural frequency [Hz] of that track (damping ratio 0.9).
    seed_strategy : SeedStrategy, dict or None
        A strategy of the seed-hardware search (:class:`ancflex.reproduce.robot_seed.
        SeedStrategy` or a mapping of its fields; scenario table ``[seed_strategy]``): what the
        old carriage does while latched, when the old foot is released and the new foot locked,
        an open-loop swing-over of the new carriage.  Needs ``new_foot_lock = "landing"``.
        ``None`` (default): the phase logic above.
    """

    length: float = 0.35
    thickness: float = 0.6e-3
    width: float = 0.02
    E: float = 110e9
    rho: float = 8800.0
    elements: int = 12
    damping_ratio: float = 0.005
    drag_cd: float = 2.0
    rho_air: float = 1.2
    g: float = 9.81
    stroke: float = 0.1
    v_max: float = 1.0
    a_max: float = 20.0
    gain: float = 2.5
    kp: float = 4.0
    kd: float = 2.0
    sample_rate: float = 500.0
    perturbation: float = 0.05
    latch_delay: float = 0.2
    contact_k: float = 2e3
    contact_b: float = 5.0
    arm_height: float = 0.02
    friction: float = 0.5
    friction_v_eps: float = 0.01
    floor: float = 0.0
    landing_side: int = 1
    new_foot_lock: str = "wrist"
    wrist_time: float = 0.3
    wrist_lean_deg: float = 0.0
    max_flips: int = 10
    t_end: float = 9.25
    h: float = 1e-3
    rho_inf: float = 0.9
    frame_dt: float = 0.05
    panel: float = 1.0
    gif_fps: int = 20
    controller: str = "designed"
    growth_rate: float = 1.5
    carriage_poles: tuple = (1.5, 1.5)
    design_modes: int = 3
    redesign_on_lock: bool = True
    nu: float = 0.33
    compare_reduced: bool = False
    latched_push: float = 0.0
    push_frequency: float = 1.5
    reduced_modes: int | None = None
    redesign_growth_rate: float | None = None
    seed_strategy: object = None

    @classmethod
    def from_scenario(cls, path=None, **overrides) -> FlippingRobot:
        """Parameters from a flipping-robot scenario file (default: the built-in copy of
        ``examples/flipping_robot.toml``).  The file is validated by the scenario loader first
        (strict keys); then every value the robot cannot take raises a
        :class:`~ancflex.errors.ScenarioError` naming the key."""
        from ..scenarios import load_scenario
        sc = load_scenario(Path(path) if path is not None else BUILTIN)
        kw = _config_from_scenario(sc)
        kw.update(overrides)
        return cls(**kw)


def _config_from_scenario(sc) -> dict:
    """:class:`FlippingRobot` fields from a validated :class:`~ancflex.scenarios.Scenario`."""
    from ..errors import ScenarioError
    from ..model import Model
    from ..scenarios.dynamics import _dynamics
    from ..scenarios.robot import drive_unit_node
    from ..scenarios.schema import Table
    S = sc.sections
    if sc.dim != 2:
        raise ScenarioError("model.dim", "the flipping robot is planar: dim = 2")
    if len(sc.bodies) != 1 or sc.bodies[0]["type"] != "cable":
        raise ScenarioError("bodies", "the flipping robot is one [[bodies]] entry of type 'cable'")
    b = sc.bodies[0]
    key = b["key"]
    sec, prm = b["params"].get("section"), b["params"]
    if sec is None or sec.shape != "rectangle":
        raise ScenarioError(key + ".section", "give the strip's section as {shape = 'rectangle', b = thickness, h = width}")
    if prm.get("mean_axial_strain") or prm.get("quadrature", 5) != 5:
        raise ScenarioError(key + ".quadrature", "the robot uses the cable defaults (quadrature 5, "
                            "mean_axial_strain false)")
    mesh = b["mesh"]
    start = mesh.coords[mesh.node_sets["start"][0], 0]
    end = mesh.coords[mesh.node_sets["end"][0], 0]
    length = float(np.linalg.norm(end - start))
    if abs(end[0] - start[0]) > 1e-12 * length or end[1] <= start[1]:
        raise ScenarioError(key + ".direction", "the strip starts upright: direction = [0, 1]")
    if start[0] != 0.0:
        raise ScenarioError(key + ".start", "the foot starts at x = 0: start = [0, floor height]")
    mat = sc.materials[b["material"]]
    kw = {"length": length, "thickness": sec.dims[0], "width": sec.dims[1], "E": mat.E, "rho": mat.rho,
          "nu": mat.nu, "elements": int(len(mesh.blocks[0].nodes))}
    g = sc.loads["gravity"]
    if g is None or g[0] != 0.0 or not g[1] < 0:
        raise ScenarioError("loads.gravity", "the robot needs gravity downwards: [0, -g]")
    kw["g"] = -g[1]
    dyn = S.get("dynamics") or {}
    if not dyn:
        raise ScenarioError("dynamics", "give t_end, h (and rho_inf) in a [dynamics] table")
    if dyn["t0"] != 0.0:
        raise ScenarioError("dynamics.t0", "the robot starts at t = 0")
    if dyn["start"] != "consistent":
        raise ScenarioError("dynamics.start", "the robot restarts at every sample: only 'consistent' "
                            "is stable (docs/robot.md, integrator note)")
    defaults = _dynamics(Table({"t_end": dyn["t_end"], "h": dyn["h"]}, "dynamics"))
    for k in ("newton", "rtol", "atol", "maxiter", "min_step", "linear_solver"):
        if dyn[k] != defaults[k]:
            raise ScenarioError(f"dynamics.{k}", f"the robot uses the integrator's default ({defaults[k]!r})")
    kw.update(t_end=dyn["t_end"], h=dyn["h"], rho_inf=dyn["rho_inf"])
    damp = S.get("damping") or {}
    if damp.get("alpha") or damp.get("beta"):
        raise ScenarioError("damping", "the robot's structural damping is robot.damping_ratio "
                            "(Rayleigh beta from the first clamped mode); leave [damping] out")
    drags = S.get("drag") or []
    if len(drags) > 1:
        raise ScenarioError("drag[1]", "one [[drag]] entry (on the strip)")
    if drags:
        d = drags[0]
        if d["body"] != b["name"]:
            raise ScenarioError(d["key"] + ".body", f"must be the strip '{b['name']}'")
        if d["width"] != kw["width"]:
            raise ScenarioError(d["key"] + ".width", f"must be the strip's width (section h = {kw['width']})")
        if d["n_points"] != 4:
            raise ScenarioError(d["key"] + ".n_points", "the robot uses 4")
        kw.update(drag_cd=d["cd"], rho_air=d["rho_air"])
    else:
        kw["drag_cd"] = 0.0
    floors = S.get("floor_contacts") or []
    if len(floors) > 1:
        raise ScenarioError("floor_contacts[1]", "one floor")
    if floors:
        f = floors[0]
        if f["bodies"] != [b["name"]]:
            raise ScenarioError(f["key"] + ".bodies", f"must be ['{b['name']}']")
        if f["axis"] not in (None, 1):
            raise ScenarioError(f["key"] + ".axis", "the floor normal is y (1)")
        kw.update(floor=f["height"], contact_k=f["stiffness"], contact_b=f["damping"],
                  friction=f["friction"], friction_v_eps=f["v_eps"])
    else:
        kw.update(floor=float(start[1]), contact_k=0.0)
    if float(start[1]) != kw["floor"]:
        raise ScenarioError(key + ".start", f"the foot stands on the floor: start = [0, {kw['floor']}]")
    units = S.get("drive_units") or []
    if len(units) != 2:
        raise ScenarioError("drive_units", "the robot has two [[drive_units]], one per end (the first "
                            "is the standing foot)")
    # the node order the robot uses: the first unit at the strip's start, the second at its end
    probe = Model(2)
    pb = probe.add_mesh(mesh, material=mat, name=b["name"], **prm)
    ends = (int(pb.node_set("start")[0]), int(pb.node_set("end")[0]))
    for u, want, what in zip(units, ends, ("start", "end")):
        if drive_unit_node(probe, u) != want:
            raise ScenarioError(u["key"] + ".nodes", f"this unit must hold the strip's {what} node")
        if u["axis"] != 0:
            raise ScenarioError(u["key"] + ".axis", "the carriages drive horizontally (axis = 0)")
        for lim in ("stroke", "v_max", "a_max"):
            if u[lim] != units[0][lim]:
                raise ScenarioError(u["key"] + "." + lim, "both units have the same limits")
    if [u["name"] for u in units] != ["A", "B"]:
        raise ScenarioError(units[0]["key"] + ".name", "the units are named 'A' (start) and 'B' (end)")
    kw.update(stroke=units[0]["stroke"], v_max=units[0]["v_max"], a_max=units[0]["a_max"])
    ctl = S.get("controller") or {}
    if not ctl:
        raise ScenarioError("controller", "the robot needs a [controller] table (at least sample_rate)")
    kw.update(controller=ctl["type"], sample_rate=ctl["sample_rate"], growth_rate=ctl["growth_rate"],
              redesign_growth_rate=ctl["redesign_growth_rate"],
              carriage_poles=tuple(ctl["carriage_poles"]), design_modes=ctl["design_modes"],
              redesign_on_lock=ctl["redesign_on_lock"], gain=ctl["gain"], kp=ctl["kp"], kd=ctl["kd"])
    if S.get("latch_rules"):
        kw.update({k: S["latch_rules"][k] for k in ("landing_side", "arm_height", "latch_delay",
                                                     "new_foot_lock", "max_flips", "latched_push",
                                                     "push_frequency")})
    if S.get("wrist"):
        kw.update(wrist_time=S["wrist"]["time"], wrist_lean_deg=S["wrist"]["lean_deg"])
    if S.get("seed_strategy"):
        kw["seed_strategy"] = dict(S["seed_strategy"])
    if S.get("robot"):
        kw.update({k: S["robot"][k] for k in ("damping_ratio", "perturbation", "compare_reduced",
                                               "reduced_modes", "frame_dt", "panel", "gif_fps")})
    return kw


# ----------------------------------------------------------------------------- the designed law
@dataclass
class RobotDesign:
    """The designed law ``a = -K (y - y0)`` for one foot, and the linear model it rests on.

    ``y = [w, x, w_dot, x_dot]``: ``w`` the horizontal position of the free end relative to
    the clamped foot, ``x`` the carriage (foot) position; ``y0`` their values at the static
    equilibrium.  ``design`` holds the placed and all closed-loop poles (continuous-time
    rates of the ZOH-sampled loop), ``lin`` the linear model (reduced, constraints
    eliminated, about the equilibrium under gravity).
    """

    K: np.ndarray
    y0: np.ndarray
    lin: object
    design: object
    foot: str
    t: float
    f1_Hz: float
    zeta1: float
    omega1: complex
    n_reduced: int
    n_states: int

    def summary(self) -> dict:
        d = self.design
        return {"foot": self.foot, "t": self.t, "gains_w_x_wdot_xdot": self.K.ravel().tolist(),
                "y0": self.y0.tolist(), "reduced_dof": self.n_reduced, "plant_states": self.n_states,
                "open_loop_f1_Hz": self.f1_Hz, "open_loop_zeta1": self.zeta1,
                "open_loop_mode1": [self.omega1.real, self.omega1.imag],
                "placed_targets": [[z.real, z.imag] for z in d.targets],
                "placed_poles": [[z.real, z.imag] for z in d.placed],
                "closed_loop_poles_lowest": [[z.real, z.imag] for z in d.poles[:8]],
                "max_real_part_unplaced": float(max(z.real for z in d.poles
                                                    if min(abs(z - w) for w in np.r_[d.targets, d.targets.conj()]) > 1e-6)),
                "newton_iterations": d.iterations}


def design_plant(system, model: Model, foot: ClampDrive, tip: ClampDrive):
    """The constraint-free state equation of the strip standing on ``foot`` (clamped, its
    carriage acceleration the input), outputs ``[w, x, w_dot, x_dot]``."""
    from ..control import ConstrainedPlant, DriveAcceleration, NodePosition, NodeVelocity
    return ConstrainedPlant(system, inputs=[DriveAcceleration(model.dofs([foot.node], ("r",), [0]))],
                            outputs=[NodePosition([tip.node], [0], relative_to=foot.node, name="w"),
                                     NodePosition([foot.node], [0], name="x"),
                                     NodeVelocity([tip.node], [0], relative_to=foot.node, name="wdot"),
                                     NodeVelocity([foot.node], [0], name="xdot")])


def straight_through_foot(model: Model, foot: ClampDrive, q: np.ndarray) -> np.ndarray:
    """The strip straight and unstrained, through the clamped ``foot`` along the direction
    of its locked tangent: the start of the load stepping towards the equilibrium under
    gravity.

    Every node gets the unit tangent; only the clamped node keeps the clamp's slope
    ``q[foot.gdofs]``, whose length is the strip's stretch there when the clamp locked (a
    dynamic state, e.g. ``1 - 1.4e-4`` in the seed-hardware gait).  Giving every node that
    short slope (as before) compressed the whole straight strip axially (about 700 N of
    internal force against 0.36 N of weight, far beyond buckling), and the load stepping
    from there did not converge (two "redesign failed" in the seed-hardware gait,
    docs/robot.md).  The clamp's own stretch is relaxed by the first Newton solve of
    :func:`~ancflex.control.find_operating_point` (load factor 0)."""
    q0 = model.reference_coordinates()
    nodes = np.arange(len(model.node_kinds))
    ry = model.dofs(nodes, ("r",), [1])
    s = q0[ry] - q0[ry].min()                       # arclength (reference: vertical strip)
    sf = s[foot.node]
    g = q[foot.gdofs]
    gh = g / np.linalg.norm(g)
    out = q.copy()
    r_f = q[foot.rdofs]
    for n, sn in zip(nodes, s, strict=True):
        out[model.dofs([n], ("r",))] = r_f + (sn - sf) * gh
        out[model.dofs([n], ("r_x",))] = gh
    out[foot.gdofs] = g
    return out


def design_controller(cfg: FlippingRobot, system, model: Model, foot: ClampDrive, tip: ClampDrive,
                      *, t: float = 0.0, q: np.ndarray | None = None) -> RobotDesign:
    """Place the first bending pair at ``growth_rate +- i omega_d`` (``omega_d`` the open
    loop's damped frequency) and the carriage pair at ``-carriage_poles[0] +- i
    carriage_poles[1]``, with the four gains of ``a = -K (y - y0)``, on the ZOH-sampled linear
    model of ``system`` (the reduced strip) about its static equilibrium on ``foot``.

    ``q`` (full coordinates, the foot's clamp active) starts the equilibrium search (default:
    the system's initial state).
    """
    from ..control import find_operating_point, linearize
    from ..control.design import place_output_feedback
    plant = design_plant(system, model, foot, tip)
    x_start = None
    if q is not None:
        qs = straight_through_foot(model, foot, q)
        qs = system.project(qs) if hasattr(system, "project") else qs
        x_start = plant.state(qs)
    op = find_operating_point(plant, t=t, x_start=x_start)
    lin = linearize(plant, op)
    ev = np.linalg.eigvals(lin.A)
    osc = ev[ev.imag > 1e-6]
    w1 = complex(osc[np.argmin(np.abs(osc))])
    sc, wc = cfg.carriage_poles
    growth = cfg.growth_rate
    if t > 0.0 and cfg.redesign_growth_rate is not None:      # a later foot
        growth = cfg.redesign_growth_rate
    targets = [complex(growth, w1.imag), complex(-sc, wc)]
    # start: velocity feedback of w and a PD on the carriage near the targets (clear pairing)
    K0 = np.array([[0.0, sc * sc + wc * wc, 2.0, 2.0 * sc]])
    d = place_output_feedback(lin.to_control(), targets, K0, dt=1.0 / cfg.sample_rate)
    y0 = np.asarray(lin.y0, dtype=float).copy()
    y0[2:] = 0.0
    return RobotDesign(K=d.K.ravel(), y0=y0, lin=lin, design=d, foot=foot.name, t=float(t),
                       f1_Hz=abs(w1) / (2 * math.pi), zeta1=-w1.real / abs(w1), omega1=w1,
                       n_reduced=int(system.ndof), n_states=int(plant.nstates))


class RobotController:
    """The DSP: phase logic, the self-excitation law and the event actions.

    Built from library parts: two :class:`~ancflex.constraints.drives.ClampDrive` units, a
    :class:`~ancflex.control.sampled.SampledLoop` (ZOH, ``sample_rate``) that drives the
    standing foot's carriage through its limits, and the latch rules of
    :mod:`ancflex.constraints.latch_rules` (``landing``: :class:`FloorCatch`, ``release``:
    :class:`DelayedRelease`, ``lock``: :class:`UprightLock`).  Phases: ``excite`` ->
    (landing) ``latched`` -> (release) ``wrist`` | ``swing`` | ``excite``.
    """

    def __init__(self, model: Model, cfg: FlippingRobot, units: list[ClampDrive], design_system=None):
        self.model = model
        self.cfg = cfg
        self.units = units
        self.design_system = design_system       # the reduced model the law is designed on
        self.designs: list[RobotDesign] = []
        if cfg.new_foot_lock not in ("landing", "vertical", "wrist"):
            raise ValueError(f"new_foot_lock must be 'landing', 'vertical' or 'wrist', got {cfg.new_foot_lock!r}")
        self.t_wrist_end = math.inf
        if cfg.controller not in ("designed", "heuristic"):
            raise ValueError(f"controller must be 'designed' or 'heuristic', got {cfg.controller!r}")
        self.foot = 0                 # index of the unit that is the clamped, driven foot
        self.phase = "excite"         # 'excite' -> 'latched' -> (release) 'excite'
        self.flips = 0
        self.log: list[dict] = []     # phase changes
        self.carriages: list[LimitedDrive] = []
        self.loop = SampledLoop(cfg.sample_rate)
        self.catch = FloorCatch(self.tip_height, self.land,
                                enabled=lambda: self.phase == "excite" and self.flips < self.cfg.max_flips,
                                arm_height=cfg.arm_height, side=cfg.landing_side, ahead=self._tip_ahead)
        self.releaser = DelayedRelease(cfg.latch_delay, self.release)
        self.ratchet = UprightLock(lambda t, q, v: self.lean(q), self.lock,
                                   enabled=lambda: self.phase == "swing")

    @property
    def tip_unit(self) -> ClampDrive:
        return self.units[1 - self.foot]

    @property
    def armed(self) -> bool:
        return self.catch.armed

    @property
    def t_release(self) -> float:
        return self.releaser.t_release

    def start(self, q: np.ndarray) -> None:
        u = self.units[self.foot]
        self.carriages.append(u.clamp_here(0.0, q))
        if self.cfg.controller == "designed":
            self.designs.append(design_controller(self.cfg, self.design_system, self.model, u,
                                                  self.tip_unit, t=0.0, q=q))

    def law(self):
        """The law of the standing foot (before the drive limiter): ``a(t, q, v, x, x_dot)``."""
        c = self.cfg
        tip = self.tip_unit.rdofs
        if c.controller == "designed":
            d = self.designs[-1]
            return OutputFeedback(d.K, d.y0, relative_outputs(tip))
        return SaturatedVelocityFeedback(c.gain, c.kp, c.kd, c.a_max, self.units[self.foot].carriage.home,
                                         lambda t, q, v, xd: float(v[tip[0]]) - xd)

    def command(self, t, q, v, x, xd) -> float:
        """The law's commanded acceleration (before the drive limiter)."""
        return self.law()(t, q, v, x, xd)

    # -- signals
    def tip_height(self, t, q, v) -> float:
        return float(q[self.tip_unit.rdofs[1]]) - self.cfg.floor

    def _tip_ahead(self, t, q, v) -> float:
        return float(q[self.tip_unit.rdofs[0]] - q[self.units[self.foot].rdofs[0]])

    # -- actions
    def sample(self, t, q, v):
        """One controller sample: compute and hold the carriage acceleration."""
        c = self.cfg
        u = self.units[self.foot]
        car = u.carriage
        if self.phase == "swing" or car is None:
            return
        if self.phase == "excite":
            self.catch.watch(t, q, v)
        if self.phase == "wrist" and t >= self.t_wrist_end - 1e-12:
            self.end_wrist(t, q, v)
        if self.phase == "excite" and self.flips < c.max_flips:
            self.loop.apply(t, q, v, car, self.command)
        elif self.phase == "latched" and c.latched_push != 0.0:
            self.loop.apply(t, q, v, car, self._push_law(q))
        else:   # brake to rest and hold
            self.loop.brake(t, car)

    def _push_law(self, q):
        """PD track of ``home + latched_push`` towards the caught end (phase 3)."""
        c = self.cfg
        car = self.units[self.foot].carriage
        side = 1.0 if self._tip_ahead(0.0, q, None) >= 0 else -1.0
        target = car.home + side * c.latched_push
        w = 2.0 * math.pi * c.push_frequency
        return lambda t, q, v, x, xd: w * w * (target - x) - 2.0 * 0.9 * w * xd

    def land(self, t, q, v):
        tip = self.tip_unit
        tip.catch(q)
        self.phase = "latched"
        self.releaser.schedule(t)
        self.log.append({"event": "landing", "t": float(t), "unit": tip.name,
                         "tip": q[tip.rdofs].tolist(),
                         "foot": q[self.units[self.foot].rdofs].tolist()})
        # the old foot's carriage brakes from now on (sample() in phase 'latched')
        self.sample(t, q, v)

    def lean(self, q, unit=None) -> float:
        """Angle [deg] of the strip at a unit's end from the upright (+: leaning to +X)."""
        u = self.units[self.foot] if unit is None else unit
        sgn = 1.0 if u is self.units[0] else -1.0     # r_x points away from A's end
        ux, uy = sgn * q[u.gdofs[0]], sgn * q[u.gdofs[1]]
        return math.degrees(math.atan2(ux, uy))

    def release(self, t, q, v):
        old = self.units[self.foot]
        new = self.tip_unit
        old.release()
        self.foot = 1 - self.foot
        self.flips += 1
        self.log.append({"event": "release", "t": float(t), "released": old.name, "new_foot": new.name,
                         "new_foot_position": q[new.rdofs].tolist(),
                         "new_foot_lean_deg": self.lean(q, new)})
        if self.cfg.new_foot_lock in ("landing", "wrist"):
            self.lock(t, q, v)
        else:
            self.phase = "swing"

    def _reuse_design(self, t, q, unit) -> None:
        """The previous gains about the new foot's present (not equilibrium) configuration."""
        import dataclasses
        d = self.designs[-1]
        y0 = np.array([float(q[self.tip_unit.rdofs[0]] - q[unit.rdofs[0]]), float(q[unit.rdofs[0]]), 0.0, 0.0])
        self.designs.append(dataclasses.replace(d, y0=y0, foot=unit.name, t=float(t)))

    def lock(self, t, q, v):
        new = self.units[self.foot]
        self.carriages.append(new.clamp_here(t, q))
        if self.cfg.new_foot_lock == "wrist":
            sgn = 1.0 if new is self.units[0] else -1.0
            new.start_wrist(t, self.cfg.wrist_time, self.cfg.wrist_lean_deg, sgn)
            self.phase = "wrist"
            self.t_wrist_end = t + self.cfg.wrist_time
            self.log.append({"event": "lock", "t": float(t), "foot": new.name,
                             "foot_position": q[new.rdofs].tolist(), "lean_deg": self.lean(q),
                             "wrist_to_deg": self.cfg.wrist_lean_deg})
            return
        self._excite_here(t, q, v)
        self.log.append({"event": "lock", "t": float(t), "foot": new.name,
                         "foot_position": q[new.rdofs].tolist(), "lean_deg": self.lean(q)})

    def end_wrist(self, t, q, v):
        """The wrist turn is over (the tangent rests at its target): excite from here."""
        new = self.units[self.foot]
        new.finish_wrist()
        self._excite_here(t, q, v)
        self.log.append({"event": "wrist", "t": float(t), "foot": new.name, "lean_deg": self.lean(q)})

    def _excite_here(self, t, q, v):
        new = self.units[self.foot]
        self.phase = "excite"
        if self.cfg.controller == "designed":
            if self.cfg.redesign_on_lock:
                try:
                    self.designs.append(design_controller(self.cfg, self.design_system, self.model,
                                                          new, self.tip_unit, t=t, q=q))
                except (ConvergenceError, np.linalg.LinAlgError) as exc:   # keep the gains, say why
                    self.log.append({"event": "redesign failed", "t": float(t),
                                     "error": f"{type(exc).__name__}: {exc}"})
                    self._reuse_design(t, q, new)
            else:
                self._reuse_design(t, q, new)

    def events(self, t_end: float) -> list:
        evs = [self.catch.event(), self.releaser.event(), self.ratchet.event()]
        return evs + self.loop.events(t_end, self.sample)


# ----------------------------------------------------------------------------- the model
def build(cfg: FlippingRobot):
    """The strip, its two latch units, gravity, damping and drag; returns (model, controller,
    info)."""
    from scipy.linalg import eigh
    mat = Material(E=cfg.E, rho=cfg.rho, nu=cfg.nu)
    m = Model(dim=2)
    mesh = straight_line([0.0, cfg.floor], [0.0, cfg.floor + cfg.length], cfg.elements)
    # planar cable: bends about z, Iz = h b^3 / 12 with b along y: b = thickness (in plane)
    sec = Section.rectangle(cfg.thickness, cfg.width)
    body = m.add_mesh(mesh, material=mat, name="strip", section=sec)
    n0, n1 = int(body.node_set("start")[0]), int(body.node_set("end")[0])
    limits = DriveLimits(cfg.stroke, cfg.v_max, cfg.a_max)
    if cfg.seed_strategy is not None:      # the seed-hardware strategies (robot_seed)
        from .robot_seed import make_units
        units = make_units(cfg, m, n0, n1, limits)
    else:
        units = [ClampDrive(m, n0, "A", limits), ClampDrive(m, n1, "B", limits)]
    m.set_gravity([0.0, -cfg.g])
    m.finalize()
    # bending modes of the strip clamped at A (constant part, no gravity): the scalar problem
    # (every eigenvalue of M, K_c = m (x) I, k (x) I is twofold, one per direction)
    ms, ks = m.m_scalar.toarray(), m.k_scalar.toarray()
    fixed = [m.scalar_index(n0, "r"), m.scalar_index(n0, "r_x")]
    free = np.setdiff1d(np.arange(m.nscalar), fixed)
    omega = np.sqrt(eigh(ks[np.ix_(free, free)], ms[np.ix_(free, free)], eigvals_only=True))
    beta = 2.0 * cfg.damping_ratio / omega[0]
    m.rayleigh = (0.0, beta)
    if cfg.drag_cd > 0:
        m.extra_forces.append(QuadraticDrag(m, ["strip"], cd=cfg.drag_cd, width=cfg.width,
                                            rho_air=cfg.rho_air))
    if cfg.contact_k > 0:
        m.extra_forces.append(FloorContact(m, body.nodes, floor=cfg.floor, k=cfg.contact_k,
                                           b=cfg.contact_b, mu=cfg.friction,
                                           v_eps=cfg.friction_v_eps))
    EI = cfg.E * sec.Iz
    rhoA = cfg.rho * sec.A
    omega_eb = 1.87510**2 * math.sqrt(EI / (rhoA * cfg.length**4))
    from ..reduction import reduce
    reduced = None
    if cfg.controller == "designed" or cfg.design_modes:
        with warnings.catch_warnings():
            # the initial velocity field is projected onto the basis (expected, not an error)
            from ..reduction import ProjectionWarning
            warnings.simplefilter("ignore", ProjectionWarning)
            reduced = reduce(m, boundary=[n0, n1], modes=cfg.design_modes)
    if cfg.seed_strategy is not None:
        from .robot_seed import SeedHardwareController as controller_class
    else:
        controller_class = RobotController
    ctl = controller_class(m, cfg, units, design_system=reduced)
    q0, _ = m.initial_state()
    ctl.start(q0)
    # small perturbation: a horizontal velocity field growing like the static tip-load shape
    s = m.node_positions(q0, body.nodes)[:, 1] - cfg.floor
    xi = s / cfg.length
    v0 = np.zeros(m.ndof)
    shape = 0.5 * xi**2 * (3.0 - xi)
    v0[m.dofs(body.nodes, ("r",), [0])] = cfg.perturbation * shape
    v0[m.dofs(body.nodes, ("r_x",), [0])] = cfg.perturbation * 1.5 * xi * (2.0 - xi) / cfg.length
    m.set_initial_velocity(v0)
    info = {"EI_Nm2": EI, "mass_per_length_kg_m": rhoA, "mass_kg": rhoA * cfg.length,
            "omega1_model_rad_s": float(omega[0]), "f1_model_Hz": float(omega[0] / (2 * math.pi)),
            "f1_euler_bernoulli_Hz": omega_eb / (2 * math.pi),
            "f2_model_Hz": float(omega[1] / (2 * math.pi)) if omega.size > 1 else float("nan"),
            "rayleigh_beta_s": beta, "damping_ratio_mode1": cfg.damping_ratio,
            "damping_ratio_mode2": beta * float(omega[1]) / 2 if omega.size > 1 else float("nan"),
            "gravity_parameter_qL3_EI": rhoA * cfg.g * cfg.length**3 / EI,
            "self_weight_buckling_qL3_EI": 7.837, "ndof": int(m.ndof)}
    if reduced is not None:
        reduced._initial = None        # project the initial state with the velocity field
        info["reduced_dof"] = int(reduced.ndof)
    if ctl.designs:
        info["design"] = ctl.designs[0].summary()
    return m, ctl, body, info


class _Power:
    """Per-step powers for the energy balance, recorded by the callback and the actions."""

    def __init__(self, model):
        self.model = model
        self.rows = []   # (t, P_constraint, P_damping, P_drag, tag) tag 'post' or 'pre'
        self.integ = None
        D = model.damping_matrix()           # constant (Rayleigh): dense, once
        self._D = None if D is None else np.asarray(D.toarray() if hasattr(D, "toarray") else D)
        self._cqt = (None, None)             # (C_q, C_q^T) of the active set
        self._extra = None                   # the extra forces in compiled code, if possible
        try:
            from ..integrate._extra_compiled import CompiledExtraForces
            self._extra = CompiledExtraForces(model)
        except (ImportError, ValueError):
            pass

    def forces(self, t, q, v, lam):
        """Generalized forces on the strip: constraints ``-C_q^T lam``, structural damping
        ``-D v``, and the extra forces (drag, floor)."""
        m = self.model
        fc = np.zeros(m.ndof)
        if lam.size:
            Cq = m.constraint_jacobian(t, q)
            if self._cqt[0] is not Cq:       # the model caches C_q per active set
                self._cqt = (Cq, Cq.T.tocsr() if hasattr(Cq, "tocsr") else np.asarray(Cq).T)
            fc = -np.asarray(self._cqt[1] @ lam).reshape(-1)
        D = self._D
        fd = -np.asarray(D @ v).reshape(-1) if D is not None else np.zeros(m.ndof)
        if self._extra is not None:
            return fc, fd, self._extra.force(t, q, v)
        fa = np.zeros(m.ndof)
        for ef in m.extra_forces:
            fa += ef.force(t, q, v)
        return fc, fd, fa

    def record(self, st, tag):
        self.rows.append((st.t, st.q.copy(), *self.forces(st.t, st.q, st.v, st.lam), tag))


def simulate_robot(cfg: FlippingRobot, *, writer=None, progress=None, energy_terms: bool = True,
                   reduced: bool = False, reduced_modes: int | None = None, compiled="auto",
                   integrator_options: dict | None = None, t0: float = 0.0,
                   setup=None, stop=None):
    """Build and run; returns ``(model, controller, body, info, solution, power_rows)``.

    ``reduced=True`` integrates the Craig-Bampton model the controller is designed on
    (``design_modes``; the two end nodes are its boundary, so latches and drives act on
    physical coordinates) instead of the full model: the controller and the events see the
    expanded full coordinates, ``solution.q`` holds the reduced ones (``system.expand``, the
    system is ``ctl.simulated_system``), and the energy terms are not recorded.
    ``reduced_modes`` simulates a reduction with that many fixed-interface modes instead
    (the controller is still designed on ``design_modes``).  ``compiled`` is the
    integrator's option (``"auto"``: the compiled path when the system has one, see
    ``docs/compiled.md``; ``False``: the Python path).  ``integrator_options`` are further
    options of the integrator (e.g. ``{"regrow_check": False}`` for the old step control, docs/robot.md).

    Restart and early stop (used by the seed-hardware search, ``benchmarks/robot_search.py``):
    ``setup(model, controller)`` is called after :func:`build` (e.g. to restore a saved state
    with ``model.set_initial_coordinates`` / ``set_initial_velocity`` and the controller's
    phase), the run then starts at ``t0`` (sample times up to ``t0`` are dropped), and
    ``stop(controller, integrator) -> bool`` is asked after every step (true: the run ends
    there, status "Stopped by the callback.").
    """
    m, ctl, body, info = build(cfg)
    if setup is not None:
        setup(m, ctl)
    pw = _Power(m)
    events = [e for e in ctl.events(cfg.t_end) if not (t0 > 0.0 and hasattr(e, "time") and e.time <= t0 + 1e-12)]
    ctl.simulated_system = m
    if reduced:
        red = ctl.design_system
        if reduced_modes is not None and reduced_modes != cfg.design_modes:
            from ..reduction import ProjectionWarning, reduce
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ProjectionWarning)
                red = reduce(m, boundary=[u.node for u in ctl.units], modes=int(reduced_modes))
            red._initial = None        # project the initial state with the velocity field
        if compiled is not False:
            # the compiled path needs the exact reduced tensors (the Green-Lagrange force is
            # cubic in the reduced coordinates); on a copy, the design model stays as it is
            import copy
            red = copy.copy(red)
            red.precompute_tensors()
        ctl.simulated_system = red
        energy_terms = False

        def expanded(fn):
            def f(t, q, v):
                return fn(t, red.expand(q), red.expand(v))
            return f

        for ev in events:
            ev.action = expanded(ev.action)
            if hasattr(ev, "g"):
                ev.g = expanded(ev.g)

    # actions see the pre-restart state through the integrator (for the energy balance)
    def wrap(fn):
        def action(t, q, v):
            if energy_terms and pw.integ is not None:
                last = pw.rows[-1]
                if not (last is not None and last[-1] == "pre" and last[0] == t):  # once per time
                    pw.record(pw.integ.state, "pre")
            return fn(t, q, v)
        return action

    for ev in events:
        ev.action = wrap(ev.action)

    def callback(integ):
        pw.integ = integ
        if energy_terms:
            pw.record(integ.state, "post")
        return bool(stop is not None and stop(ctl, integ))

    if energy_terms:
        # initial state: the integrator is not yet available; keep the initial C_q
        q_init, v_init = m.initial_state()
        Cq_init = m.constraint_jacobian(t0, q_init)
        pw.rows.append(None)
    w = SampleEventFilter(writer) if writer is not None else None
    sol = simulate(ctl.simulated_system, (t0, cfg.t_end), cfg.h, events=events, callback=callback, writer=w,
                   progress=progress, rho_inf=cfg.rho_inf, throw=False,
                   start="consistent", compiled=compiled, **(integrator_options or {}))
    if energy_terms:
        q0, v0, l0 = sol.q[0], sol.v[0], sol.multipliers(0)
        _, fd, fa = pw.forces(t0, q0, v0, np.zeros(0))
        pw.rows[0] = (t0, q0.copy(), -np.asarray(Cq_init.T @ l0).reshape(-1), fd, fa, "post")
    return m, ctl, body, info, sol, pw.rows


# ----------------------------------------------------------------------------- analysis
def energy_balance(model, sol, rows) -> dict:
    """Work of each force group over the run against the change of mechanical energy.

    Per step, the work is ``(F_n + F_{n+1}) / 2 . (q_{n+1} - q_n)`` (at a sample or event the
    left force is the one after the restart, the right force the one before it), which is
    exact for the trapezoidal rule with forces linear over a step.  Velocity jumps at events
    (inelastic catches and locks) are counted separately.  Returns the terms in J.
    """
    post = [r for r in rows if r[-1] == "post"]
    pre = {r[0]: r for r in rows if r[-1] == "pre"}
    W = np.zeros(3)
    for a, b in zip(post[:-1], post[1:]):
        right = pre.get(b[0], b)
        dq = b[1] - a[1]
        for k in range(3):
            W[k] += 0.5 * float((a[2 + k] + right[2 + k]) @ dq)
    M = model.mass()
    jumps = 0.0
    for ev in sol.events:
        if ev.name == "sample" or not np.any(ev.velocity_jump):
            continue
        i = int(np.argmin(np.abs(sol.t - ev.t)))
        vp = sol.v[i]
        vm = vp - ev.velocity_jump
        jumps += 0.5 * float(vp @ (M @ vp)) - 0.5 * float(vm @ (M @ vm))
    dE = float(sol.energy[-1] - sol.energy[0])
    resid = dE - (W.sum() + jumps)
    scale = float(np.sum(np.abs(W)) + abs(jumps))
    return {"delta_energy": dE, "work_constraints_drive": float(W[0]),
            "dissipated_structural": float(-W[1]), "work_drag_and_floor": float(W[2]),
            "impact_jumps": jumps, "residual": resid,
            "residual_relative": resid / scale if scale > 0 else 0.0}


def wrist_report(ctl, rows, cfg) -> dict:
    """Peak torque [N m] and angular rate [rad/s] of the wrist turns (``new_foot_lock =
    "wrist"``): the torque is the clamp's generalized force on the foot's slope coordinates
    ``f_g`` times the virtual rotation of the slope, ``f_g . (-g_y, g_x) / |g|^2 * |g|``
    (per radian of turn); the rate is the quintic profile's peak, ``15/8 dphi / T``."""
    turns = []
    locks = [e for e in ctl.log if e["event"] == "lock"]
    ends = [e for e in ctl.log if e["event"] == "wrist"]
    post = [r for r in rows if r is not None and r[-1] == "post"]
    for lk, en in zip(locks, ends):
        u = next(x for x in ctl.units if x.name == lk["foot"])
        tq = []
        for r in post:
            if lk["t"] <= r[0] <= en["t"]:
                g = r[1][u.gdofs]
                fg = r[2][u.gdofs]
                tq.append(float(fg @ np.array([-g[1], g[0]])))
        dphi = math.radians(abs(en["lean_deg"] - lk["lean_deg"]))
        turns.append({"foot": u.name, "t0": lk["t"], "t1": en["t"], "turn_deg": math.degrees(dphi),
                      "peak_rate_rad_s": 15.0 / 8.0 * dphi / cfg.wrist_time,
                      "peak_abs_torque_Nm": max(map(abs, tq)) if tq else float("nan")})
    return {"turns": turns}


def _shape(model, body, q, n=6):
    pts = []
    for kind, P in plots.body_surfaces(model, q, n):
        pts.append(P.reshape(-1, P.shape[-1]))
    return np.concatenate(pts)


def _state_at(sol, t):
    i = int(np.clip(np.searchsorted(sol.t, t), 0, len(sol.t) - 1))
    if i > 0 and abs(sol.t[i - 1] - t) < abs(sol.t[i] - t):
        i -= 1
    return i


def _fmt_t(t: float) -> str:
    """A time for a label: no trailing zeros (``9``, ``9.25``), at most 3 decimals."""
    return f"{t:.3f}".rstrip("0").rstrip(".")


def panel_label(k: int) -> str:
    """``a``, ``b``, ... ``z``, ``aa``, ``ab``, ...: the k-th panel's letter(s)."""
    letters = "abcdefghijklmnopqrstuvwxyz"
    return letters[k] if k < 26 else panel_label(k // 26 - 1) + letters[k % 26]


def figure_panels(path, model, body, ctl, sol, cfg) -> Path:
    """The seed's Fig. 6: one panel per ``cfg.panel`` seconds, the strip every ``frame_dt``."""
    plt = plots._mpl()
    npan = max(1, int(math.ceil(sol.t[-1] / cfg.panel - 1e-9)))
    ncol = min(3, npan)
    nrow = int(math.ceil(npan / ncol))
    A, B = ctl.units
    allx = np.concatenate([sol.q[:, A.rdofs[0]], sol.q[:, B.rdofs[0]]])
    xs = []
    for k in range(npan):
        for t in np.arange(k * cfg.panel, min((k + 1) * cfg.panel, sol.t[-1]) + 1e-9, cfg.frame_dt):
            xs.append(_shape(model, body, sol.q[_state_at(sol, t)])[:, 0])
    xs = np.concatenate(xs + [allx])
    lo, hi = xs.min() - 0.03, xs.max() + 0.03
    # panel height from the data's aspect ratio (equal axes) plus room for the titles
    ph = 4.2 * (cfg.length + 0.06) / (hi - lo) + 1.1
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.6 * ncol, ph * nrow + 0.5), squeeze=False)
    cmap = plt.get_cmap("viridis")
    for k in range(nrow * ncol):
        ax = axes[k // ncol][k % ncol]
        if k >= npan:
            ax.axis("off")
            continue
        t0, t1 = k * cfg.panel, min((k + 1) * cfg.panel, sol.t[-1])
        times = np.arange(t0, t1 + 1e-9, cfg.frame_dt)
        ax.axhline(cfg.floor, color="0.3", lw=1.2)
        ax.fill_between([lo, hi], cfg.floor - 0.03, cfg.floor, color="0.85")
        for j, t in enumerate(times):
            q = sol.q[_state_at(sol, t)]
            P = _shape(model, body, q)
            c = cmap(0.9 * j / max(1, len(times) - 1))
            ax.plot(P[:, 0], P[:, 1], color=c, lw=0.9, alpha=0.8)
            ax.plot(q[B.rdofs[0]], q[B.rdofs[1]], "o", mfc="none", mec="b", ms=4, mew=0.8)
            ax.plot(q[A.rdofs[0]], q[A.rdofs[1]], "s", mfc="none", mec="r", ms=4, mew=0.8)
        evs = [e for e in ctl.log if t0 <= e["t"] < t1 + 1e-9]
        # wrapped so that a busy second (several flips) does not run into the next panel
        # (no-break spaces inside each entry: lines break between events only)
        note = textwrap.fill("; ".join(f"{e['event']} {e['t']:.2f} s".replace(" ", "\u00a0") for e in evs), 58)
        ax.set_title(f"({panel_label(k)}) t = {_fmt_t(t0)}-{_fmt_t(t1)} s" + (f"\n{note}" if note else ""),
                     fontsize=9)
        ax.set_xlim(lo, hi)
        ax.set_ylim(cfg.floor - 0.03, cfg.floor + cfg.length + 0.03)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
        ax.set_xlabel("X [m]", fontsize=8)
        if k % ncol == 0:
            ax.set_ylabel("Y [m]", fontsize=8)
    fig.suptitle(f"flipping strip (seed Fig. 6): shapes every {cfg.frame_dt:g} s, light to dark; "
                 "end B (initial tip) blue o, end A (initial foot) red square", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def figure_drive(path, ctl, sol, cfg) -> Path:
    plt = plots._mpl()
    A, B = ctl.units
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    t = sol.t
    for car in ctl.carriages:
        t0 = car.segments[0][0]
        # the carriage drives until its unit is released (it may still move while the caught
        # end is latched), or the end
        rel = [e["t"] for e in ctl.log if e["event"] == "release" and e.get("released") == car.name
               and e["t"] > t0]
        t1 = min(rel) if rel else t[-1]
        tt = np.linspace(t0, t1, max(2, int((t1 - t0) * 2000)))
        x, v, a = car.history(tt)
        lab = f"carriage {car.name} (from {t0:.2f} s)"
        axes[0].plot(tt, x - car.home, label=lab)
        axes[1].plot(tt, v, label=lab)
        axes[2].step(tt, a, where="post", lw=0.6, label=lab)
    for ax, lim, name in ((axes[0], cfg.stroke, "x - x_home [m]"), (axes[1], cfg.v_max, "velocity [m/s]"),
                          (axes[2], cfg.a_max, "acceleration [m/s^2]")):
        ax.axhline(lim, color="k", ls=":", lw=0.8)
        ax.axhline(-lim, color="k", ls=":", lw=0.8)
        ax.set_ylabel(name)
    # above the first panel, so that many carriages (one per flip) do not hide the curves
    axes[0].legend(fontsize=6, loc="lower left", bbox_to_anchor=(0.0, 1.02), ncol=4, frameon=False)
    axes[3].plot(t, sol.q[:, B.rdofs[1]], "b", label="height of end B (initial tip)")
    axes[3].plot(t, sol.q[:, A.rdofs[1]], "r", label="height of end A (initial foot)")
    axes[3].axhline(cfg.floor, color="0.3", lw=0.8)
    axes[3].set_ylabel("height [m]")
    axes[3].set_xlabel("t [s]")
    axes[3].legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.28), ncol=2, frameon=False)
    colors = {"landing": "g", "release": "m", "lock": "c"}
    labels: dict = {}          # events at one time share one label ("release/lock")
    for e in ctl.log:
        for ax in axes:
            ax.axvline(e["t"], color=colors.get(e["event"], "k"), ls="--", lw=0.8)
        labels.setdefault(round(e["t"], 6), []).append(e["event"])
    for tt, names in labels.items():
        axes[3].text(tt, cfg.floor + cfg.length * 0.95, " " + "/".join(names), rotation=90, va="top",
                     fontsize=7, color=colors.get(names[0], "k"))
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle("ball-screw drive (limits dotted) and end heights; events dashed", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def animation(path, model, body, ctl, sol, cfg) -> Path:
    plt = plots._mpl()
    from matplotlib.animation import FuncAnimation, PillowWriter
    A, B = ctl.units
    times = np.arange(0.0, sol.t[-1] + 1e-9, 1.0 / cfg.gif_fps)
    idx = [_state_at(sol, t) for t in times]
    xs = np.concatenate([_shape(model, body, sol.q[i])[:, 0] for i in idx[::5]])
    lo, hi = xs.min() - 0.05, xs.max() + 0.05
    fig, ax = plt.subplots(figsize=(7, 3.0))

    def frame(j):
        ax.cla()
        q = sol.q[idx[j]]
        P = _shape(model, body, q, 8)
        ax.axhline(cfg.floor, color="0.3")
        ax.plot(P[:, 0], P[:, 1], "k", lw=1.5)
        ax.plot(q[B.rdofs[0]], q[B.rdofs[1]], "o", mfc="none", mec="b", ms=7)
        ax.plot(q[A.rdofs[0]], q[A.rdofs[1]], "s", mfc="none", mec="r", ms=7)
        ax.set_xlim(lo, hi)
        ax.set_ylim(cfg.floor - 0.02, cfg.floor + cfg.length + 0.02)
        ax.set_aspect("equal")
        ax.set_xlabel("X [m]", fontsize=8)
        ax.set_ylabel("Y [m]", fontsize=8)
        ax.tick_params(labelsize=7)
        evs = [e for e in ctl.log if e["t"] <= sol.t[idx[j]] + 1e-9]
        last = f"; last event: {evs[-1]['event']} at {evs[-1]['t']:.2f} s" if evs else ""
        ax.set_title(f"t = {sol.t[idx[j]]:.2f} s{last}\nend B (initial tip) blue o, end A (initial foot) red square",
                     fontsize=8)
        return []

    anim = FuncAnimation(fig, frame, frames=len(times), blit=False)
    path = Path(path)
    anim.save(path, writer=PillowWriter(fps=cfg.gif_fps))
    plt.close(fig)
    return path


def _landings(ctl) -> list[dict]:
    return [{"t": e["t"], "unit": e["unit"], "x": e["tip"][0]} for e in ctl.log if e["event"] == "landing"]


def compare_reduced(cfg: FlippingRobot, full_ctl, full_sol, *, window: float = 0.5, progress=None,
                    log=print):
    """Run the Craig-Bampton robot (``design_modes`` fixed-interface modes, the two ends as
    its boundary) in the same closed loop and compare it with the full run: flips, landing
    times and positions, and the envelope (peak horizontal tip deflection and lowest tip
    height per ``window`` seconds before the first landing).  Returns ``(table, ctl, sol)``."""
    t0 = time.perf_counter()
    m, ctl, body, info, sol, _ = simulate_robot(cfg, progress=progress, energy_terms=False, reduced=True,
                                                reduced_modes=cfg.reduced_modes)
    wall = time.perf_counter() - t0
    lf, lr = _landings(full_ctl), _landings(ctl)
    A, B = full_ctl.units
    qr = ctl.simulated_system.expand(sol.q)

    def envelope(tt, q):
        """Peak |tip - foot| (horizontal) and lowest tip height per window, before the first
        landing of either run (the same foot stands in both)."""
        t_stop = min([e["t"] for e in lf[:1] + lr[:1]] or [cfg.t_end])
        rows = []
        for a in np.arange(0.0, t_stop, window):
            sel = (tt >= a) & (tt < min(a + window, t_stop))
            if sel.any():
                rows.append([float(a), float(np.max(np.abs(q[sel, B.rdofs[0]] - q[sel, A.rdofs[0]]))),
                             float(np.min(q[sel, B.rdofs[1]]) - cfg.floor)])
        return rows
    rows = []
    for k in range(max(len(lf), len(lr))):
        a = lf[k] if k < len(lf) else None
        b = lr[k] if k < len(lr) else None
        rows.append({"landing": k + 1, "unit": (a or b)["unit"],
                     "t_full": a and a["t"], "t_reduced": b and b["t"],
                     "x_full": a and a["x"], "x_reduced": b and b["x"],
                     "dt": a["t"] - b["t"] if a and b else None,
                     "dx": a["x"] - b["x"] if a and b else None})
    table = {"reduced_dof": int(ctl.simulated_system.ndof),
             "envelope_full_t_w_h": envelope(full_sol.t, full_sol.q),
             "envelope_reduced_t_w_h": envelope(sol.t, qr), "full_dof": int(full_ctl.model.ndof),
             "design_modes": cfg.design_modes, "simulated_modes": cfg.reduced_modes or cfg.design_modes,
             "flips_full": full_ctl.flips, "flips_reduced": ctl.flips,
             "landings": rows, "wall_time_reduced_s": wall, "status_reduced": sol.message,
             "events_reduced": ctl.log}
    log(f"reduced ({table['reduced_dof']} DOF): {ctl.flips} flip(s) in {wall:.1f} s wall; full: {full_ctl.flips}")
    for r in rows:
        f = lambda v, w: "  -   " if v is None else f"{v:{w}}"
        log(f"  landing {r['landing']} ({r['unit']}): t {f(r['t_full'], '.4f')} / {f(r['t_reduced'], '.4f')} s, "
            f"x {f(r['x_full'], '.4f')} / {f(r['x_reduced'], '.4f')} m (full / reduced)")
    return table, ctl, sol


def figure_reduced(path, full_ctl, full_sol, red_ctl, red_sol, cfg) -> Path:
    """Heights of both ends, full (solid) and reduced (dashed), with the landings."""
    plt = plots._mpl()
    A, B = full_ctl.units
    qr = red_ctl.simulated_system.expand(red_sol.q)
    fig, axes = plt.subplots(2, 1, figsize=(8, 6.2), sharex=True)
    for ax, comp, name in ((axes[0], 1, "height [m]"), (axes[1], 0, "horizontal position [m]")):
        for u, col in ((B, "b"), (A, "r")):
            ax.plot(full_sol.t, full_sol.q[:, u.rdofs[comp]], col, lw=1.0,
                    label=f"end {u.name}, full ({full_ctl.model.ndof} coordinates)")
            ax.plot(red_sol.t, qr[:, u.rdofs[comp]], col + "--", lw=1.0,
                    label=f"end {u.name}, reduced ({red_ctl.simulated_system.ndof} DOF)")
        for e in _landings(full_ctl):
            ax.axvline(e["t"], color="g", lw=0.8)
        for e in _landings(red_ctl):
            ax.axvline(e["t"], color="g", ls="--", lw=0.8)
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
    axes[1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.2), ncol=2, frameon=False)
    axes[1].set_xlabel("t [s]")
    fig.suptitle("full vs Craig-Bampton robot in the same closed loop; landings green (solid full, "
                 "dashed reduced)", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run(out="out/flipping-robot", *, config: FlippingRobot | None = None, progress=None, log=print,
        **_ignored) -> dict:
    """Simulate the robot and write ``robot.h5``, ``robot_panels.png``, ``robot_drive.png``,
    ``robot.gif`` and ``summary.json`` into ``out``; returns the summary."""
    from ..io.results import ResultsWriter
    cfg = config or FlippingRobot()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    wall0 = time.perf_counter()
    writer = ResultsWriter(out / "robot.h5")
    try:
        m, ctl, body, info, sol, rows = simulate_robot(cfg, writer=writer, progress=progress)
    finally:
        writer.close()
    wall = time.perf_counter() - wall0
    log(f"simulated {sol.t[-1]:.3f} s in {wall:.1f} s wall ({sol.stats['n_steps']} steps): {sol.message}")
    for e in ctl.log:
        log(f"  {e['event']:8s} t = {e['t']:.4f} s")
    A, B = ctl.units
    foot_positions = [0.0] + [e["new_foot_position"][0] for e in ctl.log if e["event"] == "release"]
    eb = energy_balance(m, sol, rows)
    allcars = [c.history(np.array([s[0] for s in c.segments])) for c in ctl.carriages]
    drive = {"max_abs_excursion_m": max(float(np.max(np.abs(h[0] - c.home))) for h, c in zip(allcars, ctl.carriages)),
             "max_abs_velocity_m_s": max(float(np.max(np.abs(np.array([s[2] for s in c.segments])))) for c in ctl.carriages),
             "max_abs_acceleration_m_s2": max(float(np.max(np.abs(np.array([s[3] for s in c.segments])))) for c in ctl.carriages)}
    summary = {
        "example": "flipping-robot", "config": asdict(cfg), "model": info,
        "wrist": wrist_report(ctl, rows, cfg),
        "events": ctl.log,
        "flips": ctl.flips,
        "foot_positions_x_m": foot_positions,
        "distance_travelled_m": float(foot_positions[-1] - foot_positions[0]),
        "final_positions": {"A": sol.q[-1, A.rdofs].tolist(), "B": sol.q[-1, B.rdofs].tolist()},
        "energy": {"initial_J": float(sol.energy[0]), "final_J": float(sol.energy[-1]),
                   "max_J": float(np.max(sol.energy)), "balance": eb},
        "drive": drive,
        "max_constraint_residual": float(sol.stats["max_constraint_residual"]),
        "status": sol.message, "success": bool(sol.success),
        "wall_time_s": wall, "steps": int(sol.stats["n_steps"]),
    }
    try:
        import h5py
        with h5py.File(out / "robot.h5", "a") as f:
            g = f.require_group("robot")
            for c in ctl.carriages:
                g.create_dataset(f"carriage_{c.name}_{c.segments[0][0]:.4f}", data=np.array(c.segments))
            g.attrs["summary"] = json.dumps({k: v for k, v in summary.items() if k != "config"})
    except Exception as exc:  # pragma: no cover - results stay usable without the extra group
        log(f"  (could not add the drive log to robot.h5: {exc})")
    figs = [figure_panels(out / "robot_panels.png", m, body, ctl, sol, cfg),
            figure_drive(out / "robot_drive.png", ctl, sol, cfg),
            animation(out / "robot.gif", m, body, ctl, sol, cfg)]
    if cfg.compare_reduced:
        (out / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
        table, rctl, rsol = compare_reduced(cfg, ctl, sol, progress=progress, log=log)
        summary["reduced_comparison"] = table
        figs.append(figure_reduced(out / "robot_reduced.png", ctl, sol, rctl, rsol, cfg))
    summary["files"] = [str(p.name) for p in figs] + ["robot.h5", "summary.json"]
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
    log(f"distance travelled by the foot: {summary['distance_travelled_m']:+.3f} m in {ctl.flips} flip(s); "
        f"energy balance residual {eb['residual']:.2e} J ({eb['residual_relative']:.1e} of the work terms)")
    log(f"wrote {out}/summary.json, robot_panels.png, robot_drive.png, robot.gif, robot.h5")
    return summary
