"""Sinks: what a decoded stream becomes (text, JSON lines, JSON, CSV)."""
