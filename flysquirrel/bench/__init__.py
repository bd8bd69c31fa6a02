"""Benchmarks (`flysquirrel bench ...`): measured, never asserted; compare speeds only as ratios within one run.

    sim.py       env-steps/s and memory of the 240 Hz step, eager and compiled (workers: sim_worker.py)
    train.py     one PPO iteration, residual vs naive, and where its time goes
    pretrain.py  pretraining throughput, `act` latency, the default preset's time to its validation target
    policy.py    the deployed controller's latency at batch 1, torch and onnxruntime
    clients.py   env-steps/s of the one-drone gymnasium env, the torch env and the SB3 VecEnv (`bench gym`)
"""
