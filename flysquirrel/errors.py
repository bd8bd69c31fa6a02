"""Errors a user can fix: the CLI prints them as one line and exits with code 2."""


class UserError(Exception):
    """Bad input (config value, CLI flag, data file). The message names the problem and the fix."""


class ConfigError(UserError):
    """An impossible or inconsistent configuration value."""


class DataError(UserError):
    """A malformed, missing or wrong-kind data file (CSV, HDF5, checkpoint, schedule)."""


class SimulationError(RuntimeError):
    """The simulation reached a non-finite state (names the env ids)."""
