"""Built-in tasks: forward, backward, turn_left, turn_right (supplement eqs. 4-11)."""
