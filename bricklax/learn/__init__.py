"""The learners: the paper's CNN + MLP policy and the SAC critics (`networks`), the on-device
time-major ring shared by the DAgger dataset and the SAC replay (`replay`), image augmentation
(`augment`), data parallelism over a device mesh (`parallel`), the two phases (`dagger`,
`sac/`) and their learning-curve PNGs (`curves`).
"""
