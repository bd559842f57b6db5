"""Every benchmark, one module each, dispatched by ``pls bench NAME``: state checks and plain plans
(:mod:`.collision_plan`), the model backends (:mod:`.models`), the node's cycle in closed loop on
two-arm scenarios (:mod:`.two_arm`); :mod:`.ros`: the node over DDS."""
