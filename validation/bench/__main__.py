from validation.bench.benchmark import main

main()
