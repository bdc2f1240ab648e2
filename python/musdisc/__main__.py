import sys

from musdisc.cli import main

sys.exit(main())
