"""The hardware seam: the CAN bus, the motor driver, the FT300, force samples, safe-stop and
CAN dumps. Imports the protocol and the base only (no numpy, no zenoh, no plant)."""
