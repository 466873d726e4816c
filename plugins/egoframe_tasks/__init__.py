"""Built-in tasks: forward, backward, turn_left, turn_right (supplement eqs. 4-11); sidestep_left,
sidestep_right and goto (beyond the paper)."""
