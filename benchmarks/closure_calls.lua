-- 1M calls of a closure with a captured value
local function make(k)
  return function(a, b) return a + b * k end
end
local function run(n)
  local add = make(1)
  local s = 0
  local i = 0
  while i < n do
    s = add(s, i % 3)
    i = i + 1
  end
  return s
end
print(run(1000000))
