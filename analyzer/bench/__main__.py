from analyzer.bench import main

raise SystemExit(main())
