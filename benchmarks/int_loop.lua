-- 10M iterations of integer arithmetic on locals
local function run(n)
  local s = 0
  local i = 0
  while i < n do
    s = s + i % 7
    i = i + 1
  end
  return s
end
print(run(10000000))
