"""The emulated world: floor plans, scenarios, the flight, the drone's sensors (camera, ToF)."""
