import sys

from ros2_lite.cli import main

sys.exit(main())
