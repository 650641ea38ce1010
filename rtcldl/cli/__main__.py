import sys

from rtcldl.cli import main

sys.exit(main())
