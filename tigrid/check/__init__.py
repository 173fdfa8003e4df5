"""Checking plans against the exact geometry: verification and nominal conflicts."""
