"""Built-in sampling MPC planner: greedy one-step (the paper's) and multi-step CEM / MPPI."""
