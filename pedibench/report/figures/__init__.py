"""One module per figure family; figures read results, never the simulator."""
