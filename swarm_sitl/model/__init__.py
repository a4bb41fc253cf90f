"""The world as pure data and functions: scenarios, the kinematic model, episode sampling,
the world's rules (outcomes, formation error, connectivity) and the radio's loss model.

Nothing here opens a socket or starts a process; the learning layer imports only this, the
vehicle simulations in ``swarm_sitl.backends`` and ``swarm_sitl.autopilots``.
"""
