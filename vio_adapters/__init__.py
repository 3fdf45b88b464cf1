"""VIO adapter processes: turn a VIO source into monospheres wire messages on zenoh."""
