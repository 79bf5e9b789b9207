from validation.report.cli import main

main()
