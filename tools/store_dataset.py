"""The command line of `pcmf_tools.store_dataset` (the package beside this file; its docstring says
what it does): `python tools/store_dataset.py --help`."""
from pcmf_tools.store_dataset import main

if __name__ == "__main__":
    main()
