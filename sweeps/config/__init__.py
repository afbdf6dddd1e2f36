"""Input files and flags -> data: models, gains, sweep designs, uncertainty specs, tune configs."""
