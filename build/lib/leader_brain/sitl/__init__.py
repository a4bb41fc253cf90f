"""The SITL harness: one flight from Python (run folder, launch, outputs) and the terminal
ground-station view. Core install only: no torch, no gymnasium.
"""
