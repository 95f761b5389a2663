"""Simulation: robosuite tasks, scripted experts, env factory, collection and the episode runner."""
