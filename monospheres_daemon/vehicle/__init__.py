"""Vehicle interface and autopilot backends (PX4 via MAVSDK, ArduPilot via pymavlink)."""
