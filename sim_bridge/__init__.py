"""The simulated vehicle: independent slung-load physics and an emulated PX4 autopilot link."""
