"""The command line of `pcmf_tools.train_ddp` (the package beside this file; its docstring says
what it does): `python tools/train_ddp.py --help`."""
from pcmf_tools.train_ddp import main

if __name__ == "__main__":
    main()
