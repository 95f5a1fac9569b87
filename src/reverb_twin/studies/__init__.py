"""Studies that orchestrate simulation, results and reporting: reproduce, sweep, calibrate,
quick evaluations."""
