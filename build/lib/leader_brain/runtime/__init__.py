"""What flies on the leader's companion computer: mission, view, observation, scripted
controllers, the numpy policy runtime with the shipped policies, and the leader process.

Imports only numpy, the standard library and ``follower_firmware`` (never torch, gymnasium
or ``swarm_sitl``); ``tests/test_layers.py`` checks it.
"""
