from manipret.cli import main

raise SystemExit(main())
