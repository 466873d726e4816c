"""pytest plugin placeholder until the contract suites land."""
