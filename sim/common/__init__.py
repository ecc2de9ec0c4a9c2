"""What every room of ``sim`` uses: constants, the exact linear algebra of the design, input and output
folders."""
