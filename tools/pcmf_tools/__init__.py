"""Python side of pcm-factory: read a sample store with zarr-python (`read_store`), the
PyTorch dataset that draws what the Rust loader draws (`store_dataset`), the PVCNN in plain
PyTorch (`pvcnn`) and its DDP trainer (`train_ddp`). Install with `pip install -e tools/`;
the scripts beside this package (`tools/*.py`) run them from a checkout without installing.
"""
