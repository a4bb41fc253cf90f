"""The SITL's operating-system side: the vehicle, airframe and radio processes, their wire
formats and clocks, the fault watchdogs, the run summary and the launcher.

These import the model (``swarm_sitl.model``) and the vehicle simulations
(``swarm_sitl.backends``, ``swarm_sitl.autopilots``); nothing below imports them.
"""
