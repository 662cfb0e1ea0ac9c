"""The body: hardware interfaces, the car's drivers (hal.car) and the simulated stand-ins (hal.sim)."""
