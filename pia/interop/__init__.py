"""Exchange with other dataset formats (optional extras): `pia.interop.minari`."""
