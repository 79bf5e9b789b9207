from validation.report.core import main

main()
