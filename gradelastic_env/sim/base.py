"""What every world of one body shares, whatever its model (the elastic-element
:class:`~gradelastic_env.sim.world.World` and the baselines of
:mod:`gradelastic_env.bench.baselines`): the surroundings' settings and their
checks, the state accessors, the energies any state has, the sub-step arithmetic
and the energy guard's scale."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from . import checks
from .mesh import Mesh
from .settings import HalfPlane, Manipulator, half_planes
from .stepping import cap_speeds, energy_input, substeps_for

__all__ = ["WorldBase"]


class WorldBase:
    """Surroundings, accessors and energies of a world of one body (see
    :class:`~gradelastic_env.sim.world.World` for the arguments). A subclass sets
    ``dt_max`` and implements ``step``, ``reset`` and ``elastic_energy``."""

    dt_max: float = float("inf")

    def _init_surroundings(
        self,
        mesh: Mesh,
        *,
        gravity: Sequence[float] | None,
        floor: float | None,
        floor_friction: float,
        walls: Sequence[HalfPlane],
        table_friction: float,
        table_drag: float,
        damping: float,
        control_dt: float,
        safety_factor: float,
        manipulator: Manipulator | None,
        energy_blowup: float,
    ) -> None:
        if not isinstance(mesh, Mesh):
            raise checks.ParameterError("mesh", "a gradelastic_env.sim.mesh.Mesh", type(mesh))
        if mesh.n_elements == 0:
            raise ValueError("mesh must have at least one element")
        self.mesh = mesh
        d = self.dim = mesh.dim
        self.gravity = None if gravity is None else checks.vector("gravity", gravity, d)
        self.planes, self._plane_normal, self._plane_offset, self._plane_friction = half_planes(
            d, floor, floor_friction, walls)
        self._has_floor = floor is not None  # then planes[0] (half_planes puts it first)
        self.table_friction = checks.non_negative("table_friction", table_friction)
        self.table_drag = checks.non_negative("table_drag", table_drag)
        self.damping = checks.non_negative("damping", damping)
        self.control_dt = checks.positive("control_dt", control_dt)
        self.safety_factor = checks.in_range("safety_factor", safety_factor, 0.0, 1.0, low_open=True)
        self.energy_blowup = checks.positive("energy_blowup", energy_blowup)
        if manipulator is not None and not isinstance(manipulator, Manipulator):
            raise checks.ParameterError("manipulator", "a Manipulator or None", manipulator)
        self.manipulator = manipulator
        self._center = np.zeros(d)
        self._mvel = np.zeros(d)
        if manipulator is not None:
            self._center = checks.vector("manipulator.position", manipulator.position, d)
            if manipulator.shape == "cylinder" and d != 3:
                raise ValueError(f"Manipulator.shape='cylinder' is a vertical cylinder of a 3D "
                                 f"world; this mesh is {d}D (use shape='ball', a circle)")
        self._gravity_arr = np.zeros(d) if self.gravity is None else self.gravity.copy()
        self._gravity_norm = 0.0 if self.gravity is None else float(np.linalg.norm(self.gravity))

    def _init_mass(self, vertex_mass) -> None:
        mass = np.asarray(vertex_mass, dtype=np.float64)
        self._mass = mass.copy()
        self._inv_mass = np.where(mass > 0, 1.0 / np.where(mass > 0, mass, 1.0), 0.0)
        self._mass_total = float(self._mass.sum())

    # --- state -----------------------------------------------------------------------

    @property
    def positions(self) -> np.ndarray:
        """Vertex positions ``(V, d)`` (a read-only view of the live state)."""
        view = self._x.view()
        view.flags.writeable = False
        return view

    @property
    def velocities(self) -> np.ndarray:
        view = self._v.view()
        view.flags.writeable = False
        return view

    def _place(self, positions, velocities) -> None:
        """Check and copy in positions (and velocities, zero when ``None``)."""
        x = np.asarray(positions, dtype=np.float64)
        if x.shape != self._x.shape or not np.all(np.isfinite(x)):
            raise ValueError(f"positions must be finite with shape {self._x.shape}")
        if velocities is not None:
            vel = np.asarray(velocities, dtype=np.float64)
            if vel.shape != self._v.shape or not np.all(np.isfinite(vel)):
                raise ValueError(f"velocities must be finite with shape {self._v.shape}")
        np.copyto(self._x, x)
        if velocities is None:
            self._v.fill(0.0)
        else:
            np.copyto(self._v, vel)

    def set_positions(self, positions, velocities=None) -> None:
        """Place the vertices; velocities default to zero."""
        self._place(positions, velocities)

    @property
    def manipulator_position(self) -> np.ndarray:
        return self._center.copy()

    @manipulator_position.setter
    def manipulator_position(self, value) -> None:
        if self.manipulator is None:
            raise ValueError("manipulator_position needs a manipulator (manipulator=None)")
        self._center[:] = checks.vector("manipulator_position", value, self.dim)

    @property
    def manipulator_velocity(self) -> np.ndarray:
        return self._mvel.copy()

    @manipulator_velocity.setter
    def manipulator_velocity(self, value) -> None:
        """Set the manipulator's velocity; a speed above ``max_speed`` is scaled down
        to it (the sub-step was derived from that speed)."""
        if self.manipulator is None:
            raise ValueError("manipulator_velocity needs a manipulator (manipulator=None)")
        vel = checks.vector("manipulator_velocity", value, self.dim)
        cap_speeds(vel[None], float(self.manipulator.max_speed))  # as a batch does per copy
        self._mvel[:] = vel

    # --- energies --------------------------------------------------------------------

    @property
    def collapse_energy(self) -> float:
        """Elastic energy with every element collapsed to its centre (for the
        elastic-element world ``Σ_e k_e/2 Σ_i |q_i|²``): the scale of any large
        deformation."""
        return self._collapse_energy

    def kinetic_energy(self) -> float:
        return float(0.5 * np.sum(self._mass[:, None] * self._v**2))

    def potential_energy(self) -> float:
        """Gravitational ``-Σ m_i g·x_i`` (0 without gravity)."""
        if self.gravity is None:
            return 0.0
        return float(-np.sum(self._mass * (self._x @ self.gravity)))

    def _vmax(self) -> float:
        return float(np.sqrt(np.max(np.sum(self._v**2, axis=1)))) if len(self._v) else 0.0

    def substeps_for(self, control_dt: float | None = None) -> tuple[int, float]:
        """``(substeps, dt)`` that :meth:`step` uses for ``control_dt``."""
        T = self.control_dt if control_dt is None else checks.positive("control_dt", control_dt)
        return substeps_for(T, self.dt_max)

    def _energy_input(self, T: float, vmax: float, body_kinetic: bool = True) -> float:
        """What gravity and the manipulator can add in ``T`` seconds
        (:func:`~gradelastic_env.sim.stepping.energy_input`)."""
        return energy_input(self._mass_total, self._gravity_norm, self._extent,
                            self._manipulator_speed(), float(T), float(vmax), body_kinetic)

    def _manipulator_speed(self) -> float:
        return 0.0 if self.manipulator is None else float(self.manipulator.max_speed)

    def energy_limit(self, control_dt: float, e_elastic: float, e_kinetic: float) -> float:
        """Bound on the elastic energy during a control step.

        ``energy_blowup ×`` (elastic + kinetic energy at the start + the energy of
        collapsing every element to its centre + what gravity and the manipulator can
        add: ``M (½ v_max² + |g| (L + v T + |g| T²/2))``). A stable step stays orders
        of magnitude below it; an unstable one grows exponentially past it.
        """
        return self.energy_blowup * (e_elastic + e_kinetic + self._collapse_energy
                                     + self._energy_input(control_dt, self._vmax()))
