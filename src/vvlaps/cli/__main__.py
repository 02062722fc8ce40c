import sys

from vvlaps.cli import main

sys.exit(main())
