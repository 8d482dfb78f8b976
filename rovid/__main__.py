import sys

from rovid.cli import main

sys.exit(main())
