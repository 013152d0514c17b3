# The README demo: a round helium party balloon (config/default.yaml: icosphere:4, 12 cm slack).
# Played by balloon_commander (and balloon_demo) at SIM times, in seconds after a reset.
#
#   0-3 s  inflate at 0.15 mol/s of helium: 0.45 mol takes the slack 12 cm balloon to ~28 cm
#          (11.6 L, +3 kPa); it floats up (buoyancy ~0.13 N against ~5 g of rubber and gas)
#   3-4 s  hold
#   4 s    move the outlet a little off the neck (+x) and aim its jet down, tilted 17 degrees
#          towards +y (body frame): the thrust acts slightly off the centre of mass, so its
#          torque r x F spins the balloon while the jet pushes it up and sideways
#   4.5 s  release: fully open, it empties in ~3 s and spins up as it shrinks (angular
#          momentum kept while the inertia drops); skin friction then slows the spin and the
#          empty shell falls
#   9 s    end
- {t: 0.0, inflate: 0.15}
- {t: 3.0, inflate: 0.0}
- {t: 4.0, outlet: [0.04, 0.0, -0.13], frame: balloon}
- {t: 4.0, outlet_direction: [0.0, 0.3, -1.0], frame: balloon}
- {t: 4.5, release: 1.0}
- {t: 9.0, end: true}
