"""JSBSim flight models as the project uses them: loaded with no socket, trimmed,
linearized to an aircraft file (``autopilot linearize``), and flown by
:mod:`hil.sim.jsbsim_vehicle`.

Modules, in pipeline order (:mod:`hil.jsbsim.pipeline` runs them all)::

    models         find a model, copy it to a private root with its socket directives stripped
    condition      the flight condition (airspeed and its kind, altitude) from the command line
    trim           straight and level trim with JSBSim's FGTrim, refused with the failing axis
    linearize      FGLinearization reduced to [v, alpha, q, theta] and [elevator, throttle]
    actuators      the engine and surface lags measured on the frozen airframe
    validate       linear against nonlinear responses from the same trim
    choices        starter design choices
    aircraft_toml  the aircraft file written

Needs the ``jsbsim`` extra (``pip install -e '.[jsbsim]'``); nothing here imports
MAVLink or the simulator (docs/architecture.md).
"""
