from jerboa_lab.cli import main

raise SystemExit(main())
