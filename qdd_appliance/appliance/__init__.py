"""The appliance: the control tick, the loop scheduler, the rate choice and the wiring of
estimator, controller and interlocks from configuration."""
