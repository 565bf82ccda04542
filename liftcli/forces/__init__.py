"""Comfort forces at the five key postures: the forces file, and (later) the BP network."""
