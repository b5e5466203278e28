"""Simulated flights with exact truth, for the demo, the tests and test rigs: the paper's two cases, drones.

The modules, in the order a flight is made (each imports only modules listed above it):

- ``jets``: Taylor jets, a function of time with its exact time derivatives (forward mode).
- ``kinematics``: from the jets of a path and an attitude to the true state in ROS frames.
- ``worlds``: each scenario's true motion and air (mean wind, turbulence, wake vortices).
- ``sensors``: each scenario's sensors (rates, biases, noise, ``SensorErrors``) and what they record.
- ``truth``: ``Truth``, ``SimulatedFlight`` and the truth file beside a bag (format, writer, reader).
- ``flight``: the front door, ``simulate(scenario, seed)``, ``write_simulation`` and ``SCENARIOS``.

This file imports nothing, and ``truth`` imports no other module of ``sim``: the estimation pipeline
reads a truth file (``sim.truth.load_truth``) without loading the simulator.
"""
