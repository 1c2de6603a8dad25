"""Datasets: RLDS episodes on disk (ours or OpenVLA's LIBERO sets) or in memory from batched expert
rollouts, one set of transforms, and typed batches for the model.

    src = rlds.open_dataset("/data/modified_libero_rlds/libero_10_no_noops")   # or memory.from_demos(...)
    loader = Loader([(src, 1.0)], LoaderConfig.for_model(cfg), tokenizer, seed=0)
    batch = next(loader)          # Batch(observation=Observation, actions=Actions, dataset_id)

Modules: ``spec`` (OpenVLA's LIBERO feature spec, DataError), ``stats`` (dataset_statistics.json
and BOUNDS_Q99 normalization), ``episodes`` (the flat episode store both sources fill),
``rlds`` (TFDS reader and writer), ``memory`` (the in-memory source), ``augment`` (JAX image ops
matching tf.image), ``loader`` (transforms, chunks, mixtures, resumable order).
"""
