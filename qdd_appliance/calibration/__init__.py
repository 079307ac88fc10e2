"""Calibration: friction sweeps, force per amp, line fits and plant characterisation."""
