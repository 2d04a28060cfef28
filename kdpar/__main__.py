from kdpar.cli import main

main()
