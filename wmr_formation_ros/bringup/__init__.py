"""bringup layer."""
