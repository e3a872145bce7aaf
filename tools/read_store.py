"""The command line of `pcmf_tools.read_store` (the package beside this file; its docstring says
what it does): `python tools/read_store.py --help`."""
from pcmf_tools.read_store import main

if __name__ == "__main__":
    main()
