"""Flight core: trajectory tracking, heading, safety checks, mission state machine. Pure."""
