import sys

from rovid.cli import main

if __name__ == "__main__":  # not in spawned workers (rovid.sketch_check), which import this module as __mp_main__
    sys.exit(main())
