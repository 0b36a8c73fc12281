"""Vehicle models behind one protocol (`pia.dynamics.protocol`)."""
