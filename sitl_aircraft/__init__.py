"""The simulated solar HALE aircraft: model, simulation and MAVLink autopilot."""

__version__ = "0.1.0"
