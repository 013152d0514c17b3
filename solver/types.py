"""Warp structs shared by the kernels (Newton-style split: Params = model constants,
Control = inputs, Body = the per-step scalar state of the whole balloon).

All scalars that feed back into the state are float64 so the gas and rigid-body bookkeeping
does not lose digits; per-vertex data stays float32.
"""
import warp as wp

FLOW_BERNOULLI = 0
FLOW_ISENTROPIC = 1
REACTION_UNIFORM = 0
REACTION_GEODESIC = 1

# Columns of the per-vertex moment table summed once per substep (rotation.py writes them).
MOMENT_COLUMNS = 22  # m | m r (3) | m r r^T (6) | m v (3) | m r x v (3) | r x f_other (3) | f_other (3)
VOLUME_COLUMNS = 2  # p.gradV / 3 | w |gradV|^2
MomentRow = wp.types.vector(length=MOMENT_COLUMNS, dtype=wp.float64)  # one vertex's row of that table


@wp.struct
class Params:
    """Model constants (change = rebuild / re-capture)."""
    gravity: wp.vec3d  # m/s^2
    ambient_density: wp.float64  # kg/m^3
    ambient_pressure: wp.float64  # Pa
    drag_coefficient: wp.float64  # 1
    skin_friction: wp.float64  # 1, tangential friction coefficient C_f
    buoyancy: wp.int32  # 0/1
    molar_mass: wp.float64  # kg/mol
    gamma: wp.float64  # cp/cv
    temperature: wp.float64  # K
    gas_constant: wp.float64  # J/(mol K)
    excess_pressure: wp.float64  # Pa held by the stretched rubber
    rest_volume_follows_gas: wp.int32
    rest_shape_follows_gas: wp.int32
    prestrain: wp.float64  # 1
    shape_omega: wp.float32  # rad/s, natural frequency of the whole-body shape spring (0: off)
    shell_rest_volume: wp.float64  # m^3, volume of the slack shell (mesh as loaded)
    shell_mass: wp.float64  # kg
    outlet_area: wp.float64  # m^2
    discharge_coefficient: wp.float64  # 1
    flow_model: wp.int32
    reaction_mode: wp.int32
    structural_compliance: wp.float32  # m/N
    bending_compliance: wp.float32  # m/N
    volume_compliance: wp.float64  # m^3/Pa
    n_structural: wp.int32
    relaxation: wp.float32
    damping: wp.float32  # 1/s
    material: wp.int32  # 0 springs, 1 rubber membrane (gas acts as a pressure force)
    membrane_c1: wp.float32  # Pa
    membrane_c2: wp.float32  # Pa
    membrane_thickness: wp.float32  # m


@wp.struct
class Control:
    """Inputs, held until changed (like a pump and a valve)."""
    inflow: wp.float64  # mol/s added
    opening: wp.float64  # 0..1 of the outlet area
    outlet_vertex: wp.int32
    jet_direction: wp.vec3d  # body frame unit vector; zero = the surface normal at the outlet
    wind: wp.vec3d  # m/s
    hold_pressure: wp.int32  # 1: a regulator holds the excess pressure at target_excess_pressure
    target_excess_pressure: wp.float64  # Pa


@wp.struct
class Body:
    """Scalar state of the balloon as a whole (one element, lives on the device)."""
    moles: wp.float64  # mol
    volume: wp.float64  # m^3 enclosed by the shell now
    pressure: wp.float64  # Pa absolute, n R T / V
    rest_volume: wp.float64  # m^3, target V0 of the volume constraint
    rest_scale: wp.float64  # spring rest-length factor (V0 / V_rest)^(1/3)
    shape_scale: wp.float64  # (V0 / V_rest)^(1/3): the size of the shape spring's goal
    mass_scale: wp.float64  # (shell + gas mass) / shell mass
    origin: wp.vec3d  # m, world position of the frame the vertices are stored in (floating origin)
    com: wp.vec3d  # m, relative to origin
    com_velocity: wp.vec3d  # m/s
    angular_momentum: wp.vec3d  # kg m^2/s about the CoM, world frame
    omega: wp.vec3d  # rad/s, world frame
    omega_strip: wp.vec3d  # rad/s, spin moved from vertex velocities into the rigid rotation
    orientation: wp.quatd  # body -> world
    rotation_step: wp.quatd  # this substep's increment
    inertia: wp.mat33d  # kg m^2 about the CoM, world frame
    outlet_position: wp.vec3d  # m, relative to origin
    outlet_normal: wp.vec3d  # jet direction (outward), world frame
    thrust: wp.vec3d  # N on the balloon (against the jet)
    torque: wp.vec3d  # N m of the thrust about the CoM
    mass_flow: wp.float64  # kg/s out of the outlet
    jet_speed: wp.float64  # m/s
    weight_sum: wp.float64  # sum of reaction weights (geodesic mode)
    volume_lambda: wp.float64  # XPBD multiplier of the volume constraint
    volume_dlambda: wp.float64  # this iteration's increment
    spring_residual: wp.float32  # max |C| / L0 over springs at the last iteration
    substeps: wp.int64
