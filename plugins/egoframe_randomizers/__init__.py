"""Built-in randomizers: one per row of the supplement's Table 1, with that row's range as default."""
