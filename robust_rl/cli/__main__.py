import sys

from robust_rl.cli import main

sys.exit(main())
