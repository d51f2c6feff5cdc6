"""Active and semi-active control of the quarter car with seated driver (``qcar_gym/SeatSuspensionControl-v0``)."""
