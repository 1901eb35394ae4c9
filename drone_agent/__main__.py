import sys

from drone_agent.cli import main

sys.exit(main())
