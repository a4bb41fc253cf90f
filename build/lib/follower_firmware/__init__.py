"""Follower firmware: the MAVLink link, the communication protocol, setpoints and failsafe."""
