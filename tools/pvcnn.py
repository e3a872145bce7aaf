"""The command line of `pcmf_tools.pvcnn` (the package beside this file; its docstring says
what it does): `python tools/pvcnn.py --help`."""
from pcmf_tools.pvcnn import main

if __name__ == "__main__":
    main()
