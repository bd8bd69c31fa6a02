"""Figures, drawn from results and logs only (no simulation in here)."""
