# A flight config file: any subset of FlightConfig's fields (flysquirrel/config/flight.py), nested as there;
# every field left out keeps its default. Flags given beside it override it:
#   flysquirrel fly --config examples/config.yaml --duration 2.3 --wings after-b
#   flysquirrel evaluate --config examples/config.yaml --wings after-b open --episodes 64
# A run folder's config.json is such a file too (its "flight" section is read).

servo:
  model: mg92b
  rate_limit_deg_s: 420.0  # a servo 30 % slower than the MG92B's 600 deg/s (the reality-gap experiment's case)
vehicle:
  mass_kg: 0.66  # a heavier battery: +25 g over the paper's 0.635 kg
sim:
  integrator: rk4  # the converged reference scheme, 4 physics steps per 240 Hz control step
  substeps: 4
