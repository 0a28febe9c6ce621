"""Field-trial orchestration: the shim vehicles, the world's radio and truth, the controllers,
one MCAP log, and the score at the end (`trial.Trial`; `fieldbci.api` is the public face).

Nothing is imported here: `python -m fieldbci.trial.vehicle_process` (the vehicles' child
process) must not pull in the controllers and MAVSDK.
"""
