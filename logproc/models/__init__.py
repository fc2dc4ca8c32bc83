"""Torch networks and offline weight loading."""
