from liftcli.cli import main

raise SystemExit(main())
