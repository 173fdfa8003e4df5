"""``python -m tigrid``: the same as the ``tigrid`` console script."""

import sys

try:
    from tigrid.cli import main

    code = main()
except KeyboardInterrupt:  # while importing, before main's own handler is in place
    print("tigrid: interrupted", file=sys.stderr)
    code = 130
raise SystemExit(code)
