from tribodyn.cli import main

raise SystemExit(main())
