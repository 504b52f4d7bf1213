"""The learners: the paper's CNN + MLP policy and the SAC critics (`networks`), the on-device
time-major ring shared by the DAgger dataset and the SAC replay (`replay`), image augmentation
(`augment`), data parallelism over a device mesh and its checks (`parallel`), the two phases
(`dagger/`, `sac/`) on one outer loop (`loop`), the fields their configs share
(`train_config`), a training run's directory (`rundir`) and the learning-curve PNGs (`curves`).
"""
