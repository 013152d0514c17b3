"""The gas: ideal gas in the shell, moles in by inflation, out through the outlet (METHOD.md §3-4).

One thread per substep does this bookkeeping on the device, so a frame needs no host sync.
"""
import warp as wp

from .types import FLOW_BERNOULLI, Body, Control, Params

# forward only: nothing differentiates through the solver (halves the kernels' compile time)
wp.set_module_options({"enable_backward": False})


@wp.func
def bernoulli_outflow(dp: wp.float64, rho: wp.float64, area: wp.float64):
    """Incompressible orifice (paper): v = sqrt(2 dP / rho), mdot = rho A v, thrust = mdot v = 2 A dP.
    Returns (mass flow kg/s, jet speed m/s, thrust N); `area` already includes C_d and opening."""
    v = wp.sqrt(wp.float64(2.0) * dp / rho)
    mdot = rho * area * v
    return wp.vec3d(mdot, v, mdot * v)


@wp.func
def isentropic_outflow(p: wp.float64, p_amb: wp.float64, rho: wp.float64, gamma: wp.float64,
                       area: wp.float64):
    """Compressible nozzle from stagnation (p, rho): subsonic exit at ambient pressure, or choked
    (Mach 1 at the throat) below the critical pressure ratio; thrust = mdot v_e + (p_e - p_amb) A."""
    one = wp.float64(1.0)
    two = wp.float64(2.0)
    critical = wp.pow(two / (gamma + one), gamma / (gamma - one))
    ratio = p_amb / p
    if ratio < critical:
        ratio = critical
    rho_e = rho * wp.pow(ratio, one / gamma)
    v_e = wp.sqrt(two * gamma / (gamma - one) * p / rho * (one - wp.pow(ratio, (gamma - one) / gamma)))
    p_e = p * ratio
    mdot = rho_e * area * v_e
    return wp.vec3d(mdot, v_e, mdot * v_e + (p_e - p_amb) * area)


@wp.func
def gas_update(params: Params, dt: wp.float64, c: Control, outlet_frame: wp.array(dtype=wp.vec3d), b: Body,
               weight_total: wp.float64):
    """Moles in and out over dt, the new rest volume, the thrust vector and its torque."""
    rt = params.gas_constant * params.temperature
    n = b.moles + c.inflow * dt
    if c.hold_pressure != 0:  # pressure-controlled inflation: the regulator sets n for P at once
        n = (params.ambient_pressure + c.target_excess_pressure) * b.volume / rt
        b.pressure = params.ambient_pressure + c.target_excess_pressure

    # Outflow while the gas is above ambient pressure (evaluated at the start of the substep).
    dp = b.pressure - params.ambient_pressure
    area = params.outlet_area * params.discharge_coefficient * c.opening
    flow = wp.vec3d(wp.float64(0.0))
    if dp > wp.float64(0.0) and area > wp.float64(0.0):
        rho = b.pressure * params.molar_mass / rt
        if params.flow_model == FLOW_BERNOULLI:
            flow = bernoulli_outflow(dp, rho, area)
        else:
            flow = isentropic_outflow(b.pressure, params.ambient_pressure, rho, params.gamma, area)
        n_floor = params.ambient_pressure * b.volume / rt  # release stops at ambient pressure
        n_out = flow[0] / params.molar_mass * dt
        if n - n_out < n_floor:
            scale = wp.max(n - n_floor, wp.float64(0.0)) / n_out
            flow = flow * scale  # the last substep releases only what is left above ambient
            n_out = n_out * scale
        n = n - n_out
    b.moles = n
    b.mass_flow = flow[0]
    b.jet_speed = flow[1]

    # The paper raises V0 as gas goes in and lowers it as gas leaves (METHOD.md §3 closure).
    if params.rest_volume_follows_gas != 0:
        v0 = n * rt / (params.ambient_pressure + params.excess_pressure)
        b.rest_volume = wp.max(v0, params.shell_rest_volume)
    if params.material != 0:
        b.rest_volume = b.volume  # rubber: no volume target, the gas pushes on the membrane
    growth = wp.pow(b.rest_volume / params.shell_rest_volume, wp.float64(1.0) / wp.float64(3.0))
    b.shape_scale = growth  # (rotation.predict: the shape spring's goal, once here not per vertex)
    if params.rest_shape_follows_gas != 0 and params.material == 0:
        # Taut only once stretched: a slack balloon (V0 = V_rest) has unstrained springs.
        b.rest_scale = wp.max(growth / (wp.float64(1.0) + params.prestrain), wp.float64(1.0))
    b.mass_scale = wp.float64(1.0) + n * params.molar_mass / params.shell_mass

    # Jet direction: the commanded body-frame direction rotated to world, else the surface normal.
    jet = c.jet_direction
    if wp.length(jet) > wp.float64(0.0):
        jet = wp.quat_rotate(b.orientation, wp.normalize(jet))
    else:
        jet = outlet_frame[1]
    b.outlet_position = outlet_frame[0]
    b.outlet_normal = jet
    b.thrust = -flow[2] * jet
    b.torque = wp.cross(b.outlet_position - b.com, b.thrust)
    b.weight_sum = weight_total
    b.volume_lambda = wp.float64(0.0)  # XPBD multipliers restart every substep
    return b


@wp.kernel
def gas_step(
    # Model:
    params: Params,
    dt: wp.float64,
    # Control:
    control: wp.array(dtype=Control),
    # State in / out:
    outlet_frame: wp.array(dtype=wp.vec3d),  # [position, surface normal] from the surface pass
    body: wp.array(dtype=Body),
    weight_total: wp.array(dtype=wp.float64),
):
    body[0] = gas_update(params, dt, control[0], outlet_frame, body[0], weight_total[0])


@wp.func
def finish_gas(params: Params, dt: wp.float64, volume: wp.float64, b: Body):
    """After the shell has moved: its new volume and the ideal-gas pressure P = n R T / V.
    (Also moves the CoM to the end of the substep: the constraint corrections conserve momentum,
    so the new CoM is exactly c + dt v_c; done here, with the body, it costs no launch.)"""
    b.com = b.com + dt * b.com_velocity
    b.volume = volume
    b.pressure = b.moles * params.gas_constant * params.temperature / b.volume
    b.substeps = b.substeps + wp.int64(1)
    return b


@wp.kernel
def gas_finish(params: Params, dt: wp.float64, volume_sums: wp.array(dtype=wp.float64),
               body: wp.array(dtype=Body)):
    body[0] = finish_gas(params, dt, volume_sums[0], body[0])
