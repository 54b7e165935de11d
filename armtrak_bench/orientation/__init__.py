"""Orientation sources (watch orientation in the torso frame) and the facing-direction module."""
