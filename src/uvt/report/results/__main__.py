import sys

from uvt.report.results.page import main

sys.exit(main())
