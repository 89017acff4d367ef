"""Sim-IM: procedural buildings, walkers, a follow-ahead robot, and (later) the sensors of its rig."""
