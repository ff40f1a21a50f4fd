"""Other simulators and robot stacks: IR-SIM."""
